"""The analytic grasp annotation of one object: antipodal candidates, FCL check, MuJoCo trials,
written as the grasps stage's artifacts (`grasps.artifacts`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from gomp_data.grasps.antipodal import sample_antipodal
from gomp_data.grasps.artifacts import summarise, write_grasps
from gomp_data.grasps.labels import trial_labels
from gomp_data.sim.objects import SimObject
from gomp_data.sim.trial import TrialParams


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


def annotate(assets: Path, out_dir: Path, params: AnnotationParams = AnnotationParams(), seed: int = 0) -> dict:
    """Label grasps of the object in `assets` and write them into `out_dir`; returns the summary."""
    obj = SimObject(assets)
    drawn = sample_antipodal(obj.mesh, obj.collider, params.candidates, np.random.default_rng(seed), params.friction_cone)
    arrays = {"T_obj_grasp": drawn.T_obj_grasp, "width": drawn.width, "contacts": drawn.contacts, "collision": drawn.collision,
              **trial_labels(obj.xml, drawn.T_obj_grasp, drawn.collision, params.trial)}
    summary = summarise(obj.object_id, "analytic", arrays, params.trial.duration, surface_points_drawn=drawn.sampled)
    return write_grasps(out_dir, arrays, summary)
