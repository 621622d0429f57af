"""The SE(3)-diffusion grasp sampler's inference, public for the training package: a checkpoint
by its shipped name or file, a cloud encoded, draws near a grasp, energies and the open hand's
test against a cloud. `gomp` refines the grasp at a stop with it (issue 19); the sampler's
training and the grasps stage stay internal (`tests/test_layering.py`)."""

from __future__ import annotations

from pathlib import Path

from gomp_data.grasps.se3dif.checkpoints import DEFAULT
from gomp_data.grasps.se3dif.sample import encoded, energies, hand_holds_points, refine_grasps

__all__ = ["DEFAULT", "encoded", "energies", "hand_holds_points", "load", "refine_grasps"]


def load(checkpoint: str | Path = DEFAULT):
    """(network, contents) of a sampler checkpoint; ConfigError naming it when it is not one."""
    from gomp_data.grasps.se3dif.checkpoints import resolve
    from gomp_data.grasps.se3dif.train import load as load_file

    return load_file(resolve(checkpoint))
