"""What every object source returns: catalogue lines, resolved objects, and the source protocol."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

Progress = Callable[[int, int | None], None]
"""progress(bytes_done, bytes_total or None) while a source downloads."""


@dataclass(frozen=True)
class ObjectEntry:
    """One catalogue line, so a build can list what exists before fetching anything."""

    object_id: str
    available: bool
    mass: float | None
    reason: str | None = None
    family: str | None = None
    """The shape family the object is held out with (`gomp_data.splits`): variants of one shape
    on both sides of a split would make held-out objects seen ones. None: a family of its own."""


@dataclass(frozen=True)
class ObjectSpec:
    """A resolved object: a local mesh file plus where it came from (JSON-able provenance)."""

    object_id: str
    mesh_path: Path
    mass: float | None
    provenance: dict


@runtime_checkable
class ObjectSource(Protocol):
    """A catalogue of objects that can be turned into local mesh files one at a time."""

    name: str

    def entries(self) -> list[ObjectEntry]:
        """The full catalogue, sorted by object id."""
        ...

    def fetch(self, object_id: str, progress: Progress | None = None) -> ObjectSpec:
        """Make the object's mesh available locally; raises SourceError naming the object."""
        ...

