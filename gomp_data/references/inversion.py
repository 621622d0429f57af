"""Top-down inversion of grasps (paper §4.1, DESIGN.md).

T_world_obj = T_world_home · R_x(π) · T_obj_grasp⁻¹, then the object is moved along z so its
lowest point is on the table (`gomp_data.sim.rest_on_table`; the grasp moves with it).
"""

from __future__ import annotations

import numpy as np


DEFAULT_HOME = (0.5, 0.0, 0.4)
"""Gripper home position (m). The paper fixes one home pose for all objects without giving it;
0.5 m in front of a Panda's base is the middle of its table workspace; z is irrelevant after
the object is lowered onto the table."""

R_X_PI = np.diag([1.0, -1.0, -1.0, 1.0])


def home_pose(home=DEFAULT_HOME) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = home
    return T


def invert_grasps(T_obj_grasp: np.ndarray, home=DEFAULT_HOME) -> np.ndarray:
    """(N, 4, 4) object poses that put each grasp at the top-down home pose."""
    return home_pose(home) @ R_X_PI @ np.linalg.inv(np.asarray(T_obj_grasp, dtype=np.float64))
