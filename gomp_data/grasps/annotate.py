"""The analytic grasp annotation of one object: antipodal candidates, FCL check, MuJoCo trials.

Artifacts (one .npy per field, so the bytes are the same for the same seed and any reader with
numpy can load them without pickles) plus `summary.json`:
  T_obj_grasp (N,4,4) float64, width (N,), contacts (N,2,3), collision (N,) bool,
  success (N,) bool, score (N,), closing_linear, closing_angular, shaking_linear,
  shaking_angular, final_opening (N,) float64. Trial fields are 0 / False for colliding rows.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from gomp_data.files import atomic_write_bytes, atomic_write_json, npy_bytes
from gomp_data.grasps.antipodal import sample_antipodal
from gomp_data.grasps.trial import GraspTrial, TrialParams, TrialResults
from gomp_data.gripper import GripperCollider

ARRAYS = ("T_obj_grasp", "width", "contacts", "collision", "success", "score", "closing_linear", "closing_angular",
          "shaking_linear", "shaking_angular", "final_opening")


@dataclass(frozen=True)
class AnnotationParams:
    candidates: int = 2000
    """Collision-free candidates per object, as ACRONYM (2,000 grasps per object)."""
    friction_cone: float = 0.5
    """μ of the antipodal test."""
    trial: TrialParams = field(default_factory=TrialParams)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "AnnotationParams":
        d = dict(d)
        return cls(trial=TrialParams(**d.pop("trial", {})), **d)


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


def load_assets(assets: Path) -> tuple[dict, trimesh.Trimesh, list[trimesh.Trimesh]]:
    meta = json.loads((assets / "meta.json").read_text())
    mesh = trimesh.load(assets / "mesh.obj", force="mesh", process=False)
    hulls = [trimesh.load(assets / f, force="mesh", process=False) for f in meta["hull_files"]]
    return meta, mesh, hulls


def annotate(assets: Path, out_dir: Path, params: AnnotationParams = AnnotationParams(), seed: int = 0) -> dict:
    """Label grasps of the object in `assets` and write them into `out_dir`; returns the summary."""
    meta, mesh, hulls = load_assets(Path(assets))
    drawn = sample_antipodal(mesh, GripperCollider(hulls), params.candidates, np.random.default_rng(seed), params.friction_cone)
    free = ~drawn.collision
    arrays = {"T_obj_grasp": drawn.T_obj_grasp, "width": drawn.width, "contacts": drawn.contacts, "collision": drawn.collision,
              **trial_labels(Path(assets) / "object.xml", drawn.T_obj_grasp, drawn.collision, params.trial)}
    for name in ARRAYS:
        atomic_write_bytes(Path(out_dir) / f"{name}.npy", npy_bytes(arrays[name]))
    summary = {
        "object_id": meta["object_id"],
        "sampler": "analytic",
        "candidates": int(len(free)),
        "collision_free": int(free.sum()),
        "successes": int(arrays["success"].sum()),
        "success_rate_collision_free": float(arrays["success"][free].mean()) if free.any() else 0.0,
        "surface_points_drawn": drawn.sampled,
        "simulated_seconds_per_trial": params.trial.duration,
    }
    atomic_write_json(Path(out_dir) / "summary.json", summary)
    return summary


def load_grasps(folder: Path) -> dict[str, np.ndarray]:
    """The arrays `annotate` wrote, by name."""
    return {name: np.load(Path(folder) / f"{name}.npy") for name in ARRAYS}
