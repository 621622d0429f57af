"""The top-down re-grasp: the fixed top-down gripper's try at an object lying on the table
(paper §4.1). The references stage accepts a settled pose only where it passes; the field's
evaluation and the closed loop execute a predicted grasp with it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gomp_data.gripper import MAX_OPENING, collision_boxes
from gomp_data.sim.objects import SimObject
from gomp_data.sim.trial import GraspTrial, TrialParams

CLEARANCE = 0.005
"""Fingertips at least this far above the table (m)."""


@dataclass(frozen=True)
class RegraspParams:
    clearance: float = CLEARANCE
    trial: TrialParams = field(default_factory=TrialParams)

    @classmethod
    def from_build(cls, build: dict) -> "RegraspParams":
        """The re-grasp a build's references passed: the `clearance` and `trial` of its
        references parameters (a manifest's `build` entry)."""
        references = build["params"]["references"]
        return cls(references["clearance"], TrialParams(**references["trial"]))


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


class TopDownRegrasp:
    """The re-grasp of one object; its trial model is compiled once."""

    def __init__(self, obj: SimObject, params: RegraspParams = RegraspParams()) -> None:
        self.obj, self.params = obj, params
        self.trial = GraspTrial(obj.xml, params.trial)

    def run(self, T_world_obj: np.ndarray, T_world_grasp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The gripper's try at each object pose (N, 4, 4) with a grasp near it (N, 4, 4), labelled
        as the annotator labels a grasp: the grasp turned to approach straight down must leave the
        open gripper clear of the object (turning it can put a finger into a snug object) and hold
        it in the MuJoCo trial, with the fingertips `clearance` above the table. Returns the
        grasps in the object frame (N, 4, 4) and whether each passed (N,)."""
        top_down = nearest_top_down(T_world_grasp)
        T_obj_grasp = np.linalg.inv(T_world_obj) @ top_down
        ok = ~self.obj.collider.in_collision(T_obj_grasp) & (lowest_gripper_point(top_down) >= self.params.clearance)
        idx = np.flatnonzero(ok)  # only these are simulated, as the annotator simulates only free candidates
        ok[idx] = self.trial.run(T_obj_grasp[idx], T_world_obj=T_world_obj[idx]).success
        return T_obj_grasp, ok
