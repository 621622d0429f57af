"""The `grasps` stage with the diffusion sampler: sample, check as the annotator does, keep the
successful grasps, record the sampler's success rate.

The arrays are the annotator's (`grasps.annotate.ARRAYS`), holding the successful samples only;
`width` is the finger opening the trial ended with (the sampler proposes no contacts, so
`contacts` is NaN).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from gomp_data.files import atomic_write_bytes, atomic_write_json, npy_bytes, sha256_file
from gomp_data.grasps.annotate import ARRAYS, check_grasps, load_assets
from gomp_data.grasps.se3dif.data import surface_cloud
from gomp_data.grasps.se3dif.sample import sample_grasps
from gomp_data.grasps.se3dif.train import load
from gomp_data.grasps.trial import TrialParams
from gomp_data.gripper import GripperCollider


@dataclass(frozen=True)
class SynthesisParams:
    checkpoint: str
    checkpoint_sha256: str
    """Part of the stage's cache key: another checkpoint reruns the stage."""
    samples: int = 2000
    trial: TrialParams = field(default_factory=TrialParams)

    @classmethod
    def from_dict(cls, d: dict) -> "SynthesisParams":
        d = dict(d)
        return cls(trial=TrialParams(**d.pop("trial", {})), **d)


def checkpoint_params(checkpoint: Path) -> dict:
    """The stage parameters naming a checkpoint, with its hash; a clear error when it is not one."""
    load(checkpoint)
    return {"checkpoint": str(Path(checkpoint).resolve()), "checkpoint_sha256": sha256_file(checkpoint)}


def synthesize(assets: Path, out_dir: Path, params: SynthesisParams, seed: int = 0) -> dict:
    torch.set_num_threads(1)  # one object per worker process
    meta, mesh, hulls = load_assets(Path(assets))
    net, _ = load(Path(params.checkpoint))
    rng = np.random.default_rng(seed)
    T = sample_grasps(net, surface_cloud(mesh, rng), params.samples, seed)
    labels = check_grasps(Path(assets) / "object.xml", GripperCollider(hulls), T, params.trial)
    keep = labels["success"]
    arrays = {"T_obj_grasp": T, **labels}
    arrays["width"] = labels["final_opening"]
    arrays["contacts"] = np.full((len(T), 2, 3), np.nan)
    for name in ARRAYS:
        atomic_write_bytes(Path(out_dir) / f"{name}.npy", npy_bytes(arrays[name][keep]))
    summary = {
        "object_id": meta["object_id"],
        "sampler": "se3dif",
        "checkpoint_sha256": params.checkpoint_sha256,
        "samples": int(len(T)),
        "collision_free": int((~labels["collision"]).sum()),
        "successes": int(keep.sum()),
        "success_rate": float(keep.mean()) if len(T) else 0.0,
        "simulated_seconds_per_trial": params.trial.duration,
    }
    atomic_write_json(Path(out_dir) / "summary.json", summary)
    return summary
