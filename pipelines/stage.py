"""The stage contract: a pure function of an object, upstream artifacts and parameters.

A stage writes into a staging folder; the runner moves it into place and then writes the stage
record, so a record always describes complete artifacts. The cache key covers everything the
output depends on: stage name and version, parameters, the seed, and the upstream keys (or, for
the first stage, the source mesh's hash and mass).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from gomp_data.datasets import ObjectSpec
from gomp_data.files import canonical_json


@dataclass(frozen=True)
class StageContext:
    spec: ObjectSpec
    out_dir: Path
    """Empty staging folder the stage writes its artifacts into."""
    inputs: dict[str, Path]
    """Artifact folder of each required stage, by stage name."""
    params: dict
    seed: int


@dataclass(frozen=True)
class Stage:
    name: str
    version: int
    requires: tuple[str, ...]
    run: Callable[[StageContext], dict]
    """Writes artifacts into ctx.out_dir and returns a JSON-able summary for the stage record."""


def cache_key(stage: Stage, params: dict, seed: int, upstream: dict[str, str]) -> str:
    payload = {"stage": stage.name, "version": stage.version, "params": params, "seed": seed, "upstream": upstream}
    return hashlib.sha256(canonical_json(payload).encode()).hexdigest()
