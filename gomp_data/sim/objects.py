"""An object as the simulations need it, loaded once from its `assets` folder: the MJCF, the
repaired mesh (rays, resting heights), the convex hulls (FCL) and `meta.json`."""

from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path

import trimesh

from gomp_data.gripper import GripperCollider


class SimObject:
    def __init__(self, assets: str | Path) -> None:
        self.assets = Path(assets)
        self.meta: dict = json.loads((self.assets / "meta.json").read_text())
        self.mesh = trimesh.load(self.assets / "mesh.obj", force="mesh", process=False)
        self.hulls = [trimesh.load(self.assets / f, force="mesh", process=False) for f in self.meta["hull_files"]]

    @property
    def object_id(self) -> str:
        return self.meta["object_id"]

    @property
    def xml(self) -> Path:
        """The MJCF: a free body, its hulls carrying the mass."""
        return self.assets / "object.xml"

    @cached_property
    def collider(self) -> GripperCollider:
        """Gripper–hulls collision checks (FCL), built on first use."""
        return GripperCollider(self.hulls)
