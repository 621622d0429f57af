"""Object sources: the YCB catalogue, a folder of meshes, the household primitives, seeded procedural solids."""

from __future__ import annotations

import os
from pathlib import Path

from gomp_data.errors import ConfigError

from gomp_data.files import default_cache_dir

from .base import ObjectEntry, ObjectSource, ObjectSpec, Progress
from .folder import FolderSource
from .primitives import PrimitivesSource
from .procedural import ProceduralSource, parse as parse_procedural
from .ycb import YcbSource

__all__ = [
    "FolderSource",
    "ObjectEntry",
    "ObjectSource",
    "ObjectSpec",
    "PrimitivesSource",
    "ProceduralSource",
    "Progress",
    "YcbSource",
    "default_cache_dir",
    "open_source",
]


def open_source(
    spec: str,
    *,
    ycb_mirror: str | None = None,
    cache_dir: str | os.PathLike | None = None,
) -> ObjectSource:
    """The source a user names: "ycb", "primitives", "procedural:N[:SEED]" or a folder of meshes
    (write "./ycb" for a folder called ycb). `ycb_mirror` only affects "ycb"; `cache_dir` defaults to
    `$GOMP_DATA_CACHE` or `~/.cache/gomp-data`."""
    root = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    if spec == "ycb":
        return YcbSource(ycb_mirror, root)
    if spec == "primitives":
        return PrimitivesSource(root)
    if spec.startswith("procedural:"):
        return ProceduralSource(*parse_procedural(spec), root)
    if Path(spec).expanduser().is_dir():
        return FolderSource(spec)
    raise ConfigError(f"object source {spec!r}: expected 'ycb', 'primitives', 'procedural:N[:SEED]' or an existing folder of meshes")
