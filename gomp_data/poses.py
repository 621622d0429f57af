"""Pose conventions (DESIGN.md), in one place: `T_a_b` is a 4×4 homogeneous matrix (frame b in
frame a), quaternions are (w, x, y, z) as MuJoCo has them (scipy's `scalar_first`), and the 6D
rotation is the first two columns of R (Zhou et al. 2019). numpy throughout; `rotation_angle`
also takes torch tensors, so the batched field measures angles with the same formula."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def poses(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N, 4, 4) float64 poses from rotations (N, 3, 3) and translations (N, 3)."""
    R, t = np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64)
    T = np.tile(np.eye(4), (len(R), 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, t
    return T


def to_qpos(T: np.ndarray) -> np.ndarray:
    """(N, 7) free-joint qpos (position, quaternion w x y z) from (N, 4, 4) poses."""
    T = np.asarray(T, dtype=np.float64)
    return np.concatenate([T[:, :3, 3], Rotation.from_matrix(T[:, :3, :3]).as_quat(scalar_first=True)], axis=1)


def from_qpos(qpos: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses from (N, 7) free-joint qpos."""
    qpos = np.asarray(qpos, dtype=np.float64)
    return poses(Rotation.from_quat(qpos[:, 3:7], scalar_first=True).as_matrix(), qpos[:, :3])


def _namespace(x):
    """numpy, or torch for a tensor (imported only when one is given)."""
    if type(x).__module__.startswith("torch"):
        import torch

        return torch
    return np


def rotation_angle(R_a, R_b):
    """Angle (rad) of R_aᵀ R_b, broadcasting over leading dimensions; numpy arrays or torch
    tensors. atan2 of the rotation's sine and cosine parts, exact near 0 and π (arccos of the
    trace alone loses half the digits near 0)."""
    xp = _namespace(R_a)
    R = xp.swapaxes(R_a, -1, -2) @ R_b
    trace = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    axis = xp.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    return xp.arctan2((axis * axis).sum(-1) ** 0.5, trace - 1.0)


def quaternion_angle(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """Angle (rad) between unit quaternions (…, 4), either sign of each: for long trajectories,
    where converting every step to a matrix would cost more than the simulation's bookkeeping."""
    dots = np.abs(np.einsum("...i,...i->...", q_a, q_b))
    return 2 * np.arccos(np.clip(dots, 0.0, 1.0))


def rotation_6d(T: np.ndarray) -> np.ndarray:
    """(N, 6): the first two columns of each rotation, x column first."""
    T = np.asarray(T)
    return T[:, :3, :2].transpose(0, 2, 1).reshape(-1, 6)


def from_rotation_6d(r6: np.ndarray, position: np.ndarray) -> np.ndarray:
    """(N, 4, 4) float64 poses from 6D rotations (Gram–Schmidt on the two columns, x first;
    z = x × y) and positions (N, 3)."""
    r = np.asarray(r6, dtype=np.float64).reshape(-1, 2, 3)
    x = r[:, 0] / np.linalg.norm(r[:, 0], axis=1, keepdims=True)
    y = r[:, 1] - np.einsum("ni,ni->n", x, r[:, 1])[:, None] * x
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    return poses(np.stack([x, y, np.cross(x, y)], axis=2), position)
