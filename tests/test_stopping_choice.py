"""Choosing ε and K from the closed loop's traces: the replay is the stopping rule's, the choice
the grid's best total success. (A trained student's choice, with real trials, is in test_student.py.)"""

import numpy as np
import pytest

from gomp.field import EPSILON, WINDOW
from gomp.runners.stopping_choice import Trace, choose, stop_steps


def trace(dbar: list[float], object_id: str = "box") -> Trace:
    n = len(dbar)
    return Trace(object_id, np.array(dbar), np.zeros(n, dtype=bool), np.tile(np.eye(4), (n, 1, 1)), np.tile(np.eye(4), (n, 1, 1)))


def test_the_replay_stops_where_the_window_first_holds():
    traces = [trace([0.3, 0.08, 0.09, 0.2, 0.05, 0.04, 0.03]), trace([0.5, 0.4]), trace([0.05])]
    assert stop_steps(traces, 0.1, 1) == [1, None, 0]
    assert stop_steps(traces, 0.1, 2) == [2, None, None]  # a window longer than the episode never fills
    assert stop_steps(traces, 0.1, 3) == [6, None, None]
    assert stop_steps(traces, 0.06, 2) == [5, None, None]
    assert stop_steps(traces, 0.01, 1) == [None, None, None]


def test_the_choice_is_the_grid_pair_whose_stops_grasp_most_often():
    """The grasp holds from step 4 on in every episode: a stop before it fails. Of the grid only
    ε = 0.1 with K = 3 stops both episodes that late; ε = 0.05 stops one, a looser ε or a shorter
    window stops the first too early."""
    traces = [trace([0.3, 0.08, 0.09, 0.2, 0.05, 0.04, 0.03]), trace([0.3, 0.3, 0.3, 0.3, 0.09, 0.09, 0.09])]
    tried = []

    def held(pairs):
        tried.extend(pairs)
        return np.array([step >= 4 for _, step in pairs])

    result = choose(traces, held, epsilons=(0.05, 0.1, 0.25), windows=(1, 3))
    assert len(tried) == len(set(tried))  # each (episode, step) tried once, whatever the pairs that stop there
    grid = {(g["epsilon"], g["window"]): g for g in result["grid"]}
    assert grid[(0.1, 1)]["total_success_rate"] == 0.5 and grid[(0.1, 1)]["grasp_success_after_stop"] == 0.5
    assert grid[(0.1, 3)]["total_success_rate"] == 1.0 and grid[(0.25, 3)]["total_success_rate"] == 0.5
    assert grid[(0.05, 1)]["stopped"] == 1 and grid[(0.05, 1)]["total_success_rate"] == 0.5
    assert (result["epsilon"], result["window"]) == (0.1, 3) and result["episodes"] == 2 and result["objects"] == ["box"]


def test_without_a_stop_that_grasps_the_defaults_are_kept():
    """Where no pair's stops hold, nothing tells the pairs apart: `gomp.field`'s rule, marked not
    chosen; and with no episode there is nothing to choose from."""
    result = choose([trace([0.05, 0.05, 0.05])], lambda pairs: np.zeros(len(pairs), dtype=bool))
    assert (result["epsilon"], result["window"], result["chosen"]) == (EPSILON, WINDOW, False)
    with pytest.raises(ValueError, match="no episode"):
        choose([], lambda pairs: np.zeros(len(pairs), dtype=bool))
