"""The student's network (as rsl_rl's distillation calls it) and the paper's distillation loss
on hand-made batches."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation
from tensordict import TensorDict

from gomp.modules.graspability import targets
from gomp.modules.student import StudentModel, student_loss

GROUPS = {"student": ["proprio", "partial"]}
GAUSSIAN = {"class_name": "GaussianDistribution", "init_std": 1.0}


def field_targets(batch: int, seed: int = 0) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (batch, 1, 1))
    T[:, :3, :3] = Rotation.random(batch, random_state=seed).as_matrix()
    T[:, :3, 3] = rng.uniform(-0.1, 0.1, (batch, 3)) + (0.5, 0.0, 0.1)
    return targets(rng.uniform(0, 2, batch), T)


def observations(batch: int, seed: int = 0) -> TensorDict:
    generator = torch.Generator().manual_seed(seed)
    clouds = torch.rand(batch, 512, 3, generator=generator) * 0.1 + torch.tensor([0.5, 0.0, 0.05])
    return TensorDict({"proprio": torch.randn(batch, 22, generator=generator), "partial": clouds}, batch_size=[batch])


def test_the_loss_weighs_each_part_as_the_paper_does():
    target = field_targets(12)
    teacher = torch.rand(12, 6) * 2 - 1
    assert student_loss(teacher.clone(), {k: v.clone() for k, v in target.items()}, teacher, target)[0] == 0.0
    off = {"dbar": target["dbar"] + 0.5, "position": target["position"] + 0.01,
           "rotation6d": -target["rotation6d"]}  # the same grasp turned half about its approach axis
    total, parts = student_loss(teacher + 0.1, off, teacher, target)
    assert parts["action"] == pytest.approx(0.01, rel=1e-4) and parts["distance"] == pytest.approx(0.125, rel=1e-4)
    assert parts["position"] == pytest.approx(1e-4, rel=1e-3) and parts["rotation"] == pytest.approx(0.0, abs=1e-7)
    assert float(total) == pytest.approx(0.01 + 100 * 0.125 + 100 * 1e-4, rel=1e-4)
    far = dict(target, dbar=target["dbar"] + 3.0)  # Huber is linear past 1: 3 − 0.5
    assert student_loss(teacher, far, teacher, target)[1]["distance"] == pytest.approx(2.5, rel=1e-4)


def test_the_student_remembers_until_its_environment_is_done():
    obs = observations(3)
    torch.manual_seed(0)
    student = StudentModel(obs, GROUPS, "student", 6, distribution_cfg=GAUSSIAN).eval()
    with torch.no_grad():
        first = student(obs)
        assert first.shape == (3, 6) and student.get_hidden_state().shape == (2, 3, 128)
        assert student.graspability["dbar"].shape == (3,) and student.graspability["rotation6d"].shape == (3, 6)
        second = student(obs)  # the same view again: the memory makes it act otherwise
        assert not torch.allclose(first, second)
        student.reset(torch.tensor([1, 0, 0]))  # environment 0's episode ended
        third = student(obs)
    torch.testing.assert_close(third[0], first[0])
    assert not torch.allclose(third[1:], first[1:])

