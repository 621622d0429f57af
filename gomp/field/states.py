"""Object states on the table to train the field network on, with their field labels.

Two kinds, so that graspable and non-graspable states are both common: random resting poses
(random orientations dropped onto the table in MuJoCo, kept when at rest) and perturbations of
the references (shifted on the table and turned about the vertical, which keeps them resting).
The labels are the field at the state with the anchor at the nearest reference (a state without
history): d̄ = (d_soft + λ D_{i*}) / L, and the grasp to execute now, the nearest reference's
grasp moved with the object (T_world_obj · T_obj_grasp[i*]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from gomp.field import LAMBDA, TAU, anchored_distance, normalized, pose_distance
from gomp_data.sim import Settler, SimObject

WORKSPACE_XY = ((0.35, 0.65), (-0.15, 0.15))
"""Where random resting poses are dropped (m): around the point under the gripper's home."""
SHIFT = 0.08
"""Largest shift of a perturbed reference on the table (m)."""
TURN = np.pi / 2
"""Largest turn of a perturbed reference about the vertical (rad)."""


@dataclass
class States:
    T_world_obj: np.ndarray
    """(N, 4, 4)"""
    dbar: np.ndarray
    """(N,) normalised graspability distance."""
    nearest: np.ndarray
    """(N,) index of the nearest reference."""
    T_world_grasp: np.ndarray
    """(N, 4, 4) the nearest reference's grasp, moved with the object."""
    kind: np.ndarray
    """(N,) 0 random resting pose, 1 perturbed reference."""


def perturbed_references(refs: np.ndarray, count: int, rng: np.random.Generator, reach: float = 1.0) -> np.ndarray:
    """References (G, 4, 4) shifted on the table by up to `reach`·SHIFT and turned about z by up
    to `reach`·TURN, both scaled by one u² (u uniform) per state, so that small perturbations
    are common."""
    chosen = refs[rng.integers(len(refs), size=count)]
    scale = reach * rng.uniform(0, 1, count) ** 2
    turn = np.tile(np.eye(4), (count, 1, 1))
    turn[:, :3, :3] = Rotation.from_euler("z", (scale * rng.choice([-TURN, TURN], count))[:, None]).as_matrix()
    centre = chosen[:, :3, 3].copy()
    out = turn @ chosen
    out[:, :3, 3] = centre  # turn in place about the object's vertical axis
    radius, angle = SHIFT * scale, rng.uniform(0, 2 * np.pi, count)
    out[:, 0, 3] += radius * np.cos(angle)
    out[:, 1, 3] += radius * np.sin(angle)
    return out


def label(T_world_obj: np.ndarray, record: dict, tau: float = TAU, lam: float = LAMBDA) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """d̄, the nearest reference and its grasp moved with the object, for states of one object."""
    n = len(T_world_obj)
    refs = torch.from_numpy(np.asarray(record["ref_T_world_obj"], dtype=np.float64))
    keypoints = torch.from_numpy(np.asarray(record["keypoints"], dtype=np.float64))
    D = pose_distance(torch.from_numpy(T_world_obj), refs.expand(n, -1, -1, -1), keypoints.expand(n, -1, -1))
    nearest = D.argmin(-1)
    diagonal = float(np.linalg.norm(np.asarray(record["bbox_max"], dtype=np.float64) - record["bbox_min"]))
    dbar = normalized(anchored_distance(D, nearest, tau, lam), torch.full((n,), diagonal, dtype=torch.float64))
    grasps = np.asarray(record["ref_T_obj_grasp"], dtype=np.float64)[nearest.numpy()]
    return dbar.numpy(), nearest.numpy(), T_world_obj @ grasps


def object_states(record: dict, obj: SimObject, resting: int, perturbed: int, rng: np.random.Generator) -> States:
    """Training states of one shard record and its object (whose mesh the caller also needs for
    the observations): random drops in the workspace that came to rest, and perturbed references."""
    dropped = Settler(obj.xml).random_drops(obj.mesh.vertices, resting, rng, WORKSPACE_XY)
    poses = np.concatenate([dropped, perturbed_references(np.asarray(record["ref_T_world_obj"], dtype=np.float64), perturbed, rng)])
    kind = np.concatenate([np.zeros(len(poses) - perturbed, dtype=np.int8), np.ones(perturbed, dtype=np.int8)])
    dbar, nearest, grasps = label(poses, record)
    return States(poses, dbar, nearest, grasps, kind)
