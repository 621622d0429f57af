"""How any proposed grasp is labelled, whichever source proposed it: FCL collision against the
hulls, then the MuJoCo trial of the clear ones, and a score from the trial."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gomp_data.gripper import GripperCollider
from gomp_data.sim.trial import GraspTrial, TrialParams, TrialResults


def score(results: TrialResults) -> np.ndarray:
    """1 for a grasp the object did not move in during shaking, falling towards 0 the more it slid
    (1 cm or 0.1 rad of slip halves it); 0 for a failed trial."""
    slip = results.shaking_linear / 0.01 + results.shaking_angular / 0.1
    return np.where(results.success, 1.0 / (1.0 + slip), 0.0)


def trial_labels(object_xml: Path, T_obj_grasp: np.ndarray, collision: np.ndarray, params: TrialParams) -> dict[str, np.ndarray]:
    """The MuJoCo trial outcomes and score of every collision-free grasp; 0 / False for the others."""
    free = ~collision
    trial = GraspTrial(object_xml, params).run(T_obj_grasp[free])
    arrays = {}
    for name, values in {**vars(trial), "score": score(trial)}.items():
        arrays[name] = np.zeros(len(free), dtype=values.dtype)
        arrays[name][free] = values
    return arrays


def check_grasps(object_xml: Path, collider: GripperCollider, T_obj_grasp: np.ndarray, params: TrialParams) -> dict[str, np.ndarray]:
    """Grasps proposed elsewhere, labelled as the annotator labels its own: `collision` (FCL
    against the hulls) and the trial outcomes of the clear ones."""
    collision = collider.in_collision(T_obj_grasp)
    return {"collision": collision, **trial_labels(object_xml, T_obj_grasp, collision, params)}
