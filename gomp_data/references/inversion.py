"""Top-down inversion of grasps (paper §4.1, DESIGN.md) and the table clearance of the gripper.

T_world_obj = T_world_home · R_x(π) · T_obj_grasp⁻¹, then the object is moved along z so its
lowest point is on the table (the grasp moves with it).
"""

from __future__ import annotations

import numpy as np

from gomp_data.gripper import MAX_OPENING, collision_boxes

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


def rest_on_table(T_world_obj: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Each pose moved along z so the lowest of `vertices` (object frame) is at z = 0."""
    T = np.array(T_world_obj, dtype=np.float64)
    z = np.einsum("nj,kj->nk", T[:, 2, :3], vertices) + T[:, 2, 3:4]
    T[:, 2, 3] -= z.min(axis=1)
    return T


def nearest_top_down(T_world_grasp: np.ndarray) -> np.ndarray:
    """The same grasp position with the approach turned to world −z, keeping the closing axis's
    heading: what a top-down gripper does at an object that has tilted a little."""
    T = np.array(T_world_grasp, dtype=np.float64)
    x = T[:, :3, 0].copy()
    x[:, 2] = 0.0
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    z = np.broadcast_to([0.0, 0.0, -1.0], x.shape)
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, np.cross(z, x), z
    return T


def lowest_gripper_point(T_world_grasp: np.ndarray, opening: float = MAX_OPENING) -> np.ndarray:
    """(N,) lowest z of the palm and finger boxes: the fingertips for a top-down gripper."""
    corners = []
    for box in collision_boxes(opening):
        half = np.asarray(box.size) / 2
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
        corners.append(np.asarray(box.centre) + signs * half)
    corners = np.concatenate(corners)
    z = np.einsum("nj,kj->nk", T_world_grasp[:, 2, :3], corners) + T_world_grasp[:, 2, 3:4]
    return z.min(axis=1)
