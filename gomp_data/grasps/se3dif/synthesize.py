"""The `grasps` stage with the diffusion sampler: sample, label every sample as the annotator
labels its candidates, write the stage's artifacts (`grasps.artifacts`).

The sampler proposes no contacts: `contacts` is NaN, and `width` is the finger opening the trial
ended with (0 for a colliding sample, which is not simulated).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from gomp_data.errors import ConfigError
from gomp_data.files import sha256_file
from gomp_data.grasps.artifacts import summarise, write_grasps
from gomp_data.grasps.labels import check_grasps
from gomp_data.grasps.se3dif.checkpoints import MAX_OVERSAMPLE, resolve
from gomp_data.grasps.se3dif.data import surface_cloud
from gomp_data.grasps.se3dif.discriminator import load_discriminator
from gomp_data.grasps.se3dif.sample import sample_grasps
from gomp_data.grasps.se3dif.train import load
from gomp_data.sim.objects import SimObject
from gomp_data.sim.trial import TrialParams


@dataclass(frozen=True)
class SynthesisParams:
    checkpoint: str
    """A shipped checkpoint's name or a file (`checkpoints.resolve`)."""
    checkpoint_sha256: str
    """Part of the stage's cache key: another checkpoint reruns the stage."""
    samples: int = 2000
    trial: TrialParams = field(default_factory=TrialParams)
    discriminator: str | None = None
    """A discriminator file ranking the oversampled grasps instead of the energy (`sample`)."""
    discriminator_sha256: str | None = None
    max_oversample: int = MAX_OVERSAMPLE
    """Draws per grasp kept at most, more drawn where few are clear of the hulls (`sample`)."""

    @classmethod
    def from_dict(cls, d: dict) -> "SynthesisParams":
        d = dict(d)
        return cls(trial=TrialParams(**d.pop("trial", {})), **d)


def synthesize(assets: Path, out_dir: Path, params: SynthesisParams, seed: int = 0) -> dict:
    torch.set_num_threads(1)  # one object per worker process
    obj = SimObject(assets)
    path = resolve(params.checkpoint)
    if sha256_file(path) != params.checkpoint_sha256:
        raise ConfigError(f"{path} is no longer the checkpoint this build names (sha256 {params.checkpoint_sha256[:12]}…)")
    net, _ = load(path)
    ranker = None
    if params.discriminator is not None:
        if sha256_file(params.discriminator) != params.discriminator_sha256:
            raise ConfigError(f"{params.discriminator} is no longer the discriminator this build names "
                              f"(sha256 {params.discriminator_sha256[:12]}…)")
        ranker, _ = load_discriminator(Path(params.discriminator))
    T = sample_grasps(net, surface_cloud(obj.mesh, np.random.default_rng(seed)), params.samples, seed, discriminator=ranker,
                      collides=obj.collider.in_collision, max_oversample=params.max_oversample)
    labels = check_grasps(obj.xml, obj.collider, T, params.trial)
    arrays = {"T_obj_grasp": T, **labels, "width": labels["final_opening"], "contacts": np.full((len(T), 2, 3), np.nan)}
    summary = summarise(obj.object_id, "se3dif", arrays, params.trial.duration, checkpoint_sha256=params.checkpoint_sha256)
    return write_grasps(out_dir, arrays, summary)
