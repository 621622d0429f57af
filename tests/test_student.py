"""The student's network and the paper's distillation loss on hand-made batches."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from gomp.modules.graspability import targets
from gomp.modules.student import StudentModel, student_loss


def batch_targets(steps: int, batch: int, seed: int = 0) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (steps * batch, 1, 1))
    T[:, :3, :3] = Rotation.random(steps * batch, random_state=seed).as_matrix()
    T[:, :3, 3] = rng.uniform(-0.1, 0.1, (steps * batch, 3)) + (0.5, 0.0, 0.1)
    field = targets(rng.uniform(0, 2, steps * batch), T)
    return {"action": torch.as_tensor(rng.uniform(-1, 1, (steps, batch, 6)), dtype=torch.float32),
            **{k: v.view(steps, batch, *v.shape[1:]) for k, v in field.items()}}


def test_the_loss_weighs_each_part_as_the_paper_does():
    target = batch_targets(3, 4)
    exact = {k: v.clone() for k, v in target.items()}
    assert student_loss(exact, target)[0] == 0.0
    off = dict(exact, action=target["action"] + 0.1, dbar=target["dbar"] + 0.5, position=target["position"] + 0.01,
               rotation6d=-target["rotation6d"])  # the same grasp turned half about its approach axis
    total, parts = student_loss(off, target)
    assert parts["action"] == pytest.approx(0.01, rel=1e-4) and parts["distance"] == pytest.approx(0.125, rel=1e-4)
    assert parts["position"] == pytest.approx(1e-4, rel=1e-3) and parts["rotation"] == pytest.approx(0.0, abs=1e-7)
    assert float(total) == pytest.approx(0.01 + 100 * 0.125 + 100 * 1e-4, rel=1e-4)
    far = dict(exact, dbar=target["dbar"] + 3.0)  # Huber is linear past 1: 3 − 0.5
    assert student_loss(far, target)[1]["distance"] == pytest.approx(2.5, rel=1e-4)


def test_the_recurrent_core_carries_memory_step_by_step_as_over_a_sequence():
    torch.manual_seed(0)
    model = StudentModel(state_dim=22).eval()
    clouds = torch.rand(5, 2, 512, 3) * 0.1 + torch.tensor([0.5, 0.0, 0.05])
    state = torch.randn(5, 2, 22)
    with torch.no_grad():
        whole, memory = model(clouds, state)
        memory_step = None
        for t in range(5):
            step, memory_step = model(clouds[t:t + 1], state[t:t + 1], memory_step)
            for key in whole:
                torch.testing.assert_close(step[key][0], whole[key][t], atol=1e-5, rtol=1e-5)
    assert whole["action"].shape == (5, 2, 6) and whole["dbar"].shape == (5, 2) and whole["rotation6d"].shape == (5, 2, 6)
    assert memory.shape == (2, 2, 128)
    torch.testing.assert_close(memory, memory_step)
    # the grasp position is predicted relative to the cloud: moving the cloud moves it
    with torch.no_grad():
        shifted, _ = model(clouds + torch.tensor([0.05, 0.0, 0.0]), state)
    assert not torch.allclose(shifted["position"], whole["position"])
