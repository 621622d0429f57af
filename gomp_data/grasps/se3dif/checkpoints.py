"""Sampler checkpoints: the shipped one by name (package data, so a wheel install has it), any
other by file. A build names its checkpoint in the grasps stage's parameters by the shipped name
when the file is the shipped one, so the same sampler gives the same cache keys and manifest
wherever the project is installed."""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from importlib.resources import files
from pathlib import Path

from gomp_data.errors import ConfigError
from gomp_data.files import sha256_file

SHIPPED = {"se3dif-compact": "se3dif-compact.pt"}
"""Name → file in `gomp_data.models` (the repository's `models/`, whose README says how each was made)."""
DEFAULT = "se3dif-compact"
MAX_OVERSAMPLE = 16
"""The build's `max_oversample` (`sample.sample_grasps`) by default: where few draws are clear of
the hulls, up to four times the compact configuration's 4 draws a grasp."""


def shipped_path(name: str) -> Path:
    return Path(str(files("gomp_data.models").joinpath(SHIPPED[name])))


@lru_cache(maxsize=None)
def _shipped_sha256(name: str) -> str:
    return sha256_file(shipped_path(name))


def resolve(checkpoint: str | Path) -> Path:
    """The file of a shipped checkpoint's name, or the path itself."""
    return shipped_path(str(checkpoint)) if str(checkpoint) in SHIPPED else Path(checkpoint)


def checkpoint_params(checkpoint: str | Path = DEFAULT, check: bool = True) -> dict:
    """The grasps stage's `se3dif` parameters for a checkpoint: its name (the shipped name when
    the bytes are a shipped checkpoint's, else the absolute path) and sha256. With `check`, the
    file is loaded first: ConfigError naming it when it is missing or not a sampler checkpoint."""
    path = resolve(checkpoint)
    if not path.is_file():
        raise ConfigError(f"grasp checkpoint {checkpoint}: no such file")
    if check:
        from gomp_data.grasps.se3dif.train import load  # torch, only when asked

        load(path)
    digest = sha256_file(path) if str(checkpoint) not in SHIPPED else _shipped_sha256(str(checkpoint))
    name = next((n for n in SHIPPED if _shipped_sha256(n) == digest), str(path.resolve()))
    return {"checkpoint": name, "checkpoint_sha256": digest}


def load_checkpoint(path: str | Path, make: Callable, what: str) -> tuple:
    """(network, contents) of a checkpoint holding `model` (its configuration, which `make` turns
    into the network) and `state_dict`; ConfigError naming the file and `what` it should be when
    it is not one."""
    import pickle

    import torch  # only when a checkpoint is read

    try:
        data = torch.load(path, weights_only=True)
        net = make(data["model"])
        net.load_state_dict(data["state_dict"])
    except (OSError, EOFError, RuntimeError, ValueError, KeyError, TypeError, pickle.UnpicklingError) as e:
        raise ConfigError(f"{path}: not a {what} checkpoint ({e})") from e
    return net.eval(), data
