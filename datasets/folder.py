"""A folder of the user's own mesh files, one object per file."""

from __future__ import annotations

import os
from collections import defaultdict
from pathlib import Path

from gomp_data.errors import ConfigError, SourceError
from gomp_data.files import sha256_file

from .base import ObjectEntry, ObjectSpec, Progress

MESH_SUFFIXES = frozenset({".obj", ".stl", ".ply", ".off", ".glb", ".gltf"})


def scan_meshes(folder: Path) -> dict[str, Path]:
    """Mesh files directly in `folder` by stem, sorted; duplicate stems would make ids ambiguous.

    Hidden files are skipped (editor and OS droppings such as `._mug.obj`).
    """
    by_stem: dict[str, list[Path]] = defaultdict(list)
    for path in folder.iterdir():
        if path.suffix.lower() in MESH_SUFFIXES and not path.name.startswith(".") and path.is_file():
            by_stem[path.stem].append(path)
    duplicates = {stem: sorted(p.name for p in paths) for stem, paths in by_stem.items() if len(paths) > 1}
    if duplicates:
        listed = "; ".join(f"{stem}: {', '.join(names)}" for stem, names in sorted(duplicates.items()))
        raise ConfigError(f"mesh folder {folder} has several files per object id ({listed})")
    return {stem: paths[0] for stem, paths in sorted(by_stem.items())}


class FolderSource:
    """Every mesh file in one folder (not recursive); the file stem is the object id."""

    name = "folder"

    def __init__(self, folder: str | os.PathLike) -> None:
        self.folder = Path(folder).expanduser().resolve()
        if not self.folder.is_dir():
            raise ConfigError(f"mesh folder {self.folder} does not exist")
        self._meshes = scan_meshes(self.folder)

    def entries(self) -> list[ObjectEntry]:
        return [ObjectEntry(object_id, True, None) for object_id in self._meshes]

    def fetch(self, object_id: str, progress: Progress | None = None) -> ObjectSpec:
        path = self._meshes.get(object_id)
        if path is None:
            raise SourceError(f"{object_id}: no mesh file with this stem in {self.folder}")
        try:
            digest = sha256_file(path)
        except OSError as e:
            raise SourceError(f"{object_id}: cannot read {path}: {e}") from e
        provenance = {"source": "folder", "path": str(path), "file_sha256": digest}
        return ObjectSpec(object_id, path, None, provenance)
