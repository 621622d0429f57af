"""The grasps stage's contract: the artifacts and the summary every grasp source writes.

Per object, one .npy per array (no pickles; the same bytes for the same seed) for every
candidate the source proposed, colliding ones included, and `summary.json`:
  T_obj_grasp (N,4,4) float64, width (N,), contacts (N,2,3), collision (N,) bool, success (N,)
  bool, score (N,), closing_linear, closing_angular, shaking_linear, shaking_angular,
  final_opening (N,) float64. Trial fields are 0 / False for colliding rows. The shards take the
  collision-free rows of the arrays they have columns for (`GRASP_ARRAYS`, from the schema).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from gomp_data.errors import ConfigError
from gomp_data.files import atomic_write_bytes, atomic_write_json, npy_bytes
from gomp_data.shards.schema import GRASP_ARRAYS

ARRAYS = (*GRASP_ARRAYS, "contacts", "collision")
"""Every array file of the stage: the shard's per-grasp columns, the contacts and the FCL result."""
SAMPLERS = ("analytic", "se3dif")


@dataclass(frozen=True)
class GraspSummary:
    """`summary.json`: the same fields whichever source proposed the grasps."""

    object_id: str
    sampler: str
    """analytic (antipodal candidates) or se3dif (the SE(3)-diffusion sampler)."""
    candidates: int
    """Grasps proposed: the rows of every array."""
    collision_free: int
    """Of them, clear of the hulls (FCL): the ones the trial simulated."""
    successes: int
    success_rate: float
    """successes / candidates: a colliding candidate counts as a failure."""
    success_rate_collision_free: float
    """successes / collision_free (0 when none is clear)."""
    simulated_seconds_per_trial: float
    surface_points_drawn: int | None
    """analytic: surface points drawn to find the candidates; None for se3dif (it draws none)."""
    checkpoint_sha256: str | None
    """se3dif: the sampler checkpoint that proposed them; None for analytic."""

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "GraspSummary":
        return cls(**d)


def summarise(object_id: str, sampler: str, arrays: dict[str, np.ndarray], simulated_seconds_per_trial: float,
              surface_points_drawn: int | None = None, checkpoint_sha256: str | None = None) -> GraspSummary:
    """The summary of one object's labelled candidates."""
    if sampler not in SAMPLERS:
        raise ValueError(f"grasp sampler {sampler!r}: expected one of {', '.join(SAMPLERS)}")
    success, free = arrays["success"], ~arrays["collision"]
    return GraspSummary(
        object_id=object_id, sampler=sampler, candidates=int(len(success)), collision_free=int(free.sum()),
        successes=int(success.sum()), success_rate=float(success.mean()) if len(success) else 0.0,
        success_rate_collision_free=float(success[free].mean()) if free.any() else 0.0,
        simulated_seconds_per_trial=simulated_seconds_per_trial, surface_points_drawn=surface_points_drawn,
        checkpoint_sha256=checkpoint_sha256)


def write_grasps(out_dir: Path, arrays: dict[str, np.ndarray], summary: GraspSummary) -> dict:
    """Write every array and `summary.json` into the stage's folder; returns the summary as a dict
    (the stage record's)."""
    lengths = {name: len(arrays[name]) for name in ARRAYS}
    if len(set(lengths.values())) != 1 or summary.candidates != lengths["success"]:
        raise ValueError(f"grasp arrays of unequal lengths or not the summary's {summary.candidates}: {lengths}")
    for name in ARRAYS:
        atomic_write_bytes(Path(out_dir) / f"{name}.npy", npy_bytes(arrays[name]))
    atomic_write_json(Path(out_dir) / "summary.json", summary.to_dict())
    return summary.to_dict()


def load_grasps(folder: Path) -> dict[str, np.ndarray]:
    """The arrays of a grasps stage folder, by name."""
    return {name: np.load(Path(folder) / f"{name}.npy") for name in ARRAYS}


def load_summary(folder: Path) -> GraspSummary:
    """The summary of a grasps stage folder; ConfigError when it is missing or of another shape
    (written before grasps stage version 3: the stage reruns on the next build)."""
    path = Path(folder) / "summary.json"
    try:
        return GraspSummary.from_dict(json.loads(path.read_text()))
    except (OSError, ValueError, TypeError) as e:
        raise ConfigError(f"{path}: not a grasps summary of this version ({e}); build again to rerun the grasps stage") from e
