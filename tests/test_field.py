"""The graspability field against a float64 reference written straight from the paper's equations."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from gomp.field import (GraspabilityField, StoppingRule, anchored_distance, hard_min_distance, is_success, normalized,
                        pose_distance, potential, shaped_reward, soft_min_distance, total_reward)


def random_poses(rng: np.random.Generator, *shape: int) -> np.ndarray:
    n = int(np.prod(shape))
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    T[:, :3, 3] = rng.uniform(-0.3, 0.3, (n, 3))
    return T.reshape(*shape, 4, 4)


@pytest.fixture()
def batch():
    rng = np.random.default_rng(0)
    B, G, K = 64, 10, 8
    half = rng.uniform(0.02, 0.15, (B, 1, 3))
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    return random_poses(rng, B), random_poses(rng, B, G), corners[None] * half, rng


def reference_D(poses, refs, keypoints):
    """Eq. 2 with loops: mean over keypoints of ‖T(s) p_k − T(ŝ_i) p_k‖."""
    B, G = refs.shape[:2]
    D = np.zeros((B, G))
    for b in range(B):
        for i in range(G):
            total = 0.0
            for p in keypoints[b]:
                a = poses[b, :3, :3] @ p + poses[b, :3, 3]
                c = refs[b, i, :3, :3] @ p + refs[b, i, :3, 3]
                total += math.dist(a, c)
            D[b, i] = total / len(keypoints[b])
    return D


def t(x):
    return torch.from_numpy(np.asarray(x))


def test_field_matches_the_equations_in_float64(batch):
    poses, refs, keypoints, rng = batch
    D_ref = reference_D(poses, refs, keypoints)
    D = pose_distance(t(poses), t(refs), t(keypoints)).numpy()
    np.testing.assert_allclose(D, D_ref, atol=1e-6, rtol=0)
    tau, lam = 0.02, 0.5
    anchor = rng.integers(0, refs.shape[1], len(poses))
    soft_ref = np.array([-tau * math.log(sum(math.exp(-d / tau) for d in row)) for row in D_ref])
    np.testing.assert_allclose(hard_min_distance(t(D_ref)).numpy(), D_ref.min(1), atol=1e-6, rtol=0)
    np.testing.assert_allclose(soft_min_distance(t(D_ref), tau).numpy(), soft_ref, atol=1e-6, rtol=0)
    tilde_ref = soft_ref + lam * D_ref[np.arange(len(anchor)), anchor]
    np.testing.assert_allclose(anchored_distance(t(D_ref), t(anchor), tau, lam).numpy(), tilde_ref, atol=1e-6, rtol=0)
    d_prev, d_next = rng.uniform(0, 0.3, 64), rng.uniform(0, 0.3, 64)
    phi = lambda d: 0.3 * 0.995 ** (200.0 * d)  # noqa: E731 - the appendix's potential, by hand
    np.testing.assert_allclose(potential(t(d_next)).numpy(), phi(d_next), atol=1e-12)
    np.testing.assert_allclose(shaped_reward(t(d_prev), t(d_next)).numpy(), 0.995 * phi(d_next) - phi(d_prev), atol=1e-12)
    np.testing.assert_allclose(total_reward(t(d_prev), t(d_next)).numpy(), 0.2 * d_prev + 1.0 * d_next)
    diag = np.linalg.norm(2 * keypoints[:, -1], axis=-1)
    np.testing.assert_allclose(normalized(t(tilde_ref), t(diag)).numpy(), tilde_ref / diag)


def test_soft_min_bounds_and_limit(batch):
    poses, refs, keypoints, _ = batch
    D = pose_distance(t(poses), t(refs), t(keypoints))
    hard = hard_min_distance(D)
    for tau in (0.1, 0.01, 1e-3):
        soft = soft_min_distance(D, tau)
        assert torch.all(soft <= hard + 1e-12)
        assert torch.all(hard - soft <= tau * math.log(D.shape[1]) + 1e-12)  # the log-sum-exp bound
    assert torch.allclose(soft_min_distance(D, 1e-6), hard, atol=1e-5)


def test_distance_is_invariant_to_a_common_rigid_transform(batch):
    poses, refs, keypoints, rng = batch
    W = random_poses(rng, 1)[0]
    D = pose_distance(t(poses), t(refs), t(keypoints))
    moved = pose_distance(t(W @ poses), t(W @ refs), t(keypoints))
    assert torch.allclose(D, moved, atol=1e-9)
    assert torch.allclose(pose_distance(t(refs[:, 3]), t(refs), t(keypoints))[:, 3], torch.zeros(len(poses), dtype=D.dtype))


def test_gradient_is_finite_at_a_reference(batch):
    poses, refs, keypoints, _ = batch
    at_reference = t(refs[:, 0]).clone().requires_grad_(True)
    pose_distance(at_reference, t(refs), t(keypoints)).sum().backward()
    assert torch.isfinite(at_reference.grad).all()


def test_reward_is_positive_exactly_when_the_distance_falls(batch):
    rng = batch[3]
    d_prev, d_next = t(rng.uniform(0, 0.5, 1000)), t(rng.uniform(0, 0.5, 1000))
    reward = shaped_reward(d_prev, d_next, gamma=1.0)
    assert torch.equal(reward > 0, d_next < d_prev)


def test_padding_mask_ignores_missing_references(batch):
    poses, refs, keypoints, _ = batch
    mask = torch.ones(refs.shape[:2], dtype=torch.bool)
    mask[:, 4:] = False
    D = pose_distance(t(poses), t(refs), t(keypoints), mask)
    assert torch.allclose(hard_min_distance(D), hard_min_distance(pose_distance(t(poses), t(refs[:, :4]), t(keypoints))))
    assert torch.isfinite(soft_min_distance(D)).all()


def test_success_needs_a_near_reference_and_rest():
    refs = torch.eye(4, dtype=torch.float64).repeat(2, 3, 1, 1)
    refs[:, 1, :3, 3] = torch.tensor([0.5, 0.0, 0.0])
    poses = refs[:, 1].clone()
    poses[0, 0, 3] += 0.04  # 4 cm from reference 1
    poses[1, :3, :3] = torch.from_numpy(Rotation.from_euler("z", 20, degrees=True).as_matrix())  # 20° off every reference
    still, moving = torch.zeros(2, dtype=torch.float64), torch.full((2,), 0.02, dtype=torch.float64)
    assert is_success(poses, refs, still, still).tolist() == [True, False]
    assert is_success(poses, refs, moving, still).tolist() == [False, False]


def test_stopping_rule_needs_the_whole_window_below_epsilon():
    rule = StoppingRule(2, window=3, epsilon=0.1)
    steps = [[0.05, 0.05], [0.05, 0.2], [0.05, 0.05], [0.05, 0.05], [0.05, 0.05]]
    stops = [rule.update(torch.tensor(s)).tolist() for s in steps]
    assert stops == [[False, False], [False, False], [True, False], [True, False], [True, True]]
    rule.reset(torch.tensor([0]))
    assert rule.update(torch.tensor([0.05, 0.05])).tolist() == [False, True]


def test_field_carries_the_anchor_and_pays_for_progress(batch):
    poses, refs, keypoints, _ = batch
    refs_t, kp, start = t(refs), t(keypoints), t(poses)
    diag = torch.linalg.vector_norm(kp[:, -1] - kp[:, 0], dim=-1)
    field = GraspabilityField(refs_t, kp, diag, tau=0.01, lam=0.5, window=2, epsilon=0.05)
    field.reset(start)
    D0 = pose_distance(start, refs_t, kp)
    assert torch.equal(field.anchor, D0.argmin(-1))
    d0 = anchored_distance(D0, D0.argmin(-1), 0.01, 0.5)
    # every object jumps onto its reference 2: scored against the old anchor, then re-anchored
    D1 = pose_distance(refs_t[:, 2], refs_t, kp)
    first = field.step(refs_t[:, 2])
    assert torch.allclose(first.distance, anchored_distance(D1, D0.argmin(-1), 0.01, 0.5))
    assert torch.allclose(first.reward, shaped_reward(d0, first.distance))
    assert torch.all(first.anchor == 2)
    second = field.step(refs_t[:, 2])
    assert torch.allclose(second.distance, soft_min_distance(D1, 0.01))  # the anchor term is 0 at i*
    assert torch.all(second.reward > 0) == bool(torch.all(second.distance < first.distance))
    assert torch.equal(second.normalized, second.distance / diag)
    assert torch.equal(second.stop, (second.normalized < 0.05) & (first.normalized < 0.05))
    assert second.stop.any() and not first.stop.any()
