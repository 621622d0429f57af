"""MuJoCo helpers shared by the grasp trial and the settling check."""

from __future__ import annotations

import os

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation


def thread_data(model: mujoco.MjModel, threads: int = 0) -> list[mujoco.MjData]:
    """One MjData per rollout thread: `threads`, else $GOMP_DATA_THREADS (1 inside a build's
    worker processes, where the pool is the parallelism), else one per core."""
    n = threads or int(os.environ.get("GOMP_DATA_THREADS", 0)) or os.cpu_count() or 1
    return [mujoco.MjData(model) for _ in range(n)]


def poses_to_qpos(T: np.ndarray) -> np.ndarray:
    """(N, 7) free-joint qpos (position, quaternion w x y z) from (N, 4, 4) poses."""
    quat = Rotation.from_matrix(T[:, :3, :3]).as_quat()[:, [3, 0, 1, 2]]
    return np.concatenate([T[:, :3, 3], quat], axis=1)


def qpos_to_poses(qpos: np.ndarray) -> np.ndarray:
    T = np.tile(np.eye(4), (len(qpos), 1, 1))
    T[:, :3, :3] = Rotation.from_quat(qpos[:, [4, 5, 6, 3]]).as_matrix()
    T[:, :3, 3] = qpos[:, :3]
    return T
