"""Choosing the student's stopping rule, ε and K, from its own closed loop (issue 19, item 3).

The rule stops when the student's d̂ has stayed below ε for K steps (`gomp.field.StoppingRule`),
and a stop is worth what the grasp tried there is worth. So the choice is made on episodes of the
loop itself, on objects the student did not train on (the build's validation split): the student
runs each episode to its end without stopping, recording at every step its d̂, its grasp, the
object's pose and whether that pose is a manipulation success; every (ε, K) of a grid is then
replayed on those traces through the same `StoppingRule`, the grasp at each replayed stop is
tried in the top-down re-grasp trial, and the pair with the highest total success (stopped and
held) is kept, ties going to the more precise stop, then to the shorter window, then to the
smaller ε. Where no stop of the grid grasps, nothing tells the pairs apart and `gomp.field`'s
defaults are kept (`chosen` false). The choice and the whole grid go into the student's
checkpoint (`gomp.runners.student.chosen_stopping` picks the objects: the validation split's,
or the training objects where there are none).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from gomp.envs import GompEnv
from gomp.field import EPSILON, WINDOW, StoppingRule, is_success
from gomp.modules.graspability import grasp_poses
from gomp.runners.student_eval import grasp_trials, loop_env, try_grasps
from gomp.runners.teacher_eval import episode_settings, quotas
from gomp_data.shards import GraspSets

EPSILONS = (0.025, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3)
WINDOWS = (1, 3, 5, 10)


@dataclass(frozen=True)
class ChoiceConfig:
    episodes: int = 8
    """Per object."""
    envs_per_object: int = 4
    epsilons: tuple[float, ...] = EPSILONS
    windows: tuple[int, ...] = WINDOWS
    seed: int = 0


@dataclass
class Trace:
    """One episode of the loop run to its end: per step, what the student predicted and where the object was."""
    object_id: str
    dbar: np.ndarray
    """(T,) the student's d̂."""
    success: np.ndarray
    """(T,) the pose within the tolerances of a reference and at rest (the paper's speeds)."""
    poses: np.ndarray
    """(T, 4, 4) the object, world frame."""
    grasps: np.ndarray
    """(T, 4, 4) the student's grasp, world frame."""


def record_traces(env: GompEnv, model, episodes: int) -> list[Trace]:
    """Run `model` (a built student) in the loop's environments `env` without stopping,
    `episodes` an object; episodes MuJoCo found unstable are counted, not kept, as in the loop."""
    quota, count = quotas(env, episodes), np.zeros(env.num_envs, dtype=int)
    steps: list[list[tuple]] = [[] for _ in range(env.num_envs)]
    traces: list[Trace] = []
    obs = env.get_observations()
    model.reset()
    while (count < quota).any():
        with torch.no_grad():
            actions = model(obs)
        state = env.state()
        success = is_success(torch.from_numpy(state["T_obj"]), env.field.refs, *(
            torch.from_numpy(np.linalg.norm(state[k], axis=1)) for k in ("linvel", "angvel")), env.field.mask).numpy()
        dbar, grasps = model.graspability["dbar"].numpy(), grasp_poses(model.graspability)
        for i in np.flatnonzero(count < quota):
            steps[i].append((dbar[i], success[i], state["T_obj"][i], grasps[i]))
        obs, _, done, _ = env.step(actions)
        unstable = {e["env"] for e in env.episodes if e["unstable"]}
        env.episodes.clear()
        for i in np.flatnonzero(done.numpy() & (count < quota)):
            if i not in unstable:
                traces.append(Trace(env.slot[i].object_id, *map(np.array, zip(*steps[i]))))
            steps[i], count[i] = [], count[i] + 1
        model.reset(done)
    return traces


def stop_steps(traces: list[Trace], epsilon: float, window: int) -> list[int | None]:
    """Where the stopping rule would have stopped each episode (its step), or None: the rule
    itself replayed on the recorded d̂, steps after an episode's end never stopping it."""
    length = max(len(t.dbar) for t in traces)
    dbar = torch.full((len(traces), length), torch.inf, dtype=torch.float64)
    for i, t in enumerate(traces):
        dbar[i, :len(t.dbar)] = torch.from_numpy(t.dbar.astype(np.float64))
    rule, stops = StoppingRule(len(traces), window, epsilon), [None] * len(traces)
    for step in range(length):
        for i in np.flatnonzero(rule.update(dbar[:, step]).numpy()):
            stops[i] = step if stops[i] is None else stops[i]
    return stops


def choose(traces: list[Trace], held: Callable[[list[tuple[int, int]]], np.ndarray], epsilons=EPSILONS,
           windows=WINDOWS) -> dict:
    """The (ε, K) of the grid with the highest total success on `traces`, and the grid;
    `held(pairs)` tries the grasps at (trace, step) pairs. ValueError without a trace."""
    if not traces:
        raise ValueError("no episode to choose the stopping rule from")
    stops = {(e, k): stop_steps(traces, e, k) for k in windows for e in epsilons}
    pairs = sorted({(i, s) for found in stops.values() for i, s in enumerate(found) if s is not None})
    outcome = dict(zip(pairs, held(pairs))) if pairs else {}
    grid = []
    for (epsilon, window), found in stops.items():
        stopped = [(i, s) for i, s in enumerate(found) if s is not None]
        grasped = sum(bool(outcome[p]) for p in stopped)
        grid.append({"epsilon": epsilon, "window": window, "stopped": len(stopped),
                     "manipulation_success": sum(bool(traces[i].success[s]) for i, s in stopped) / len(traces),
                     "grasp_success_after_stop": grasped / len(stopped) if stopped else None,
                     "total_success_rate": grasped / len(traces)})
    best = max(grid, key=lambda g: (g["total_success_rate"], g["grasp_success_after_stop"] or 0.0, -g["window"], -g["epsilon"]))
    chosen = best["total_success_rate"] > 0
    return {"epsilon": best["epsilon"] if chosen else EPSILON, "window": best["window"] if chosen else WINDOW,
            "chosen": chosen, "episodes": len(traces), "objects": sorted({t.object_id for t in traces}), "grid": grid}


def choose_stopping(model, sets: GraspSets, objects: list[str], student: dict, config: ChoiceConfig = ChoiceConfig(),
                    **env_config) -> dict:
    """ε and K for `model` from its traces on `objects`, the grasps tried in the re-grasp trial."""
    env = loop_env(student, sets, objects, config.envs_per_object, config.seed, env_config)
    try:
        traces, trials, settings = record_traces(env, model, config.episodes), grasp_trials(env, sets), episode_settings(env)
    finally:
        env.close()

    def held(pairs: list[tuple[int, int]]) -> np.ndarray:
        return try_grasps(trials, [traces[i].object_id for i, _ in pairs], np.stack([traces[i].poses[t] for i, t in pairs]),
                          np.stack([traces[i].grasps[t] for i, t in pairs]))

    return choose(traces, held, config.epsilons, config.windows) | settings
