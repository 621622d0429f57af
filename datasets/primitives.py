"""Procedural household-like objects built with manifold3d: watertight solids at real sizes (metres).

Each generator takes its dimensions as keyword arguments; the same numbers are recorded as the
object's provenance, so an object is fully described by (generator, params). Every solid stands
on z = 0 and is centred in x and y.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import trimesh
from manifold3d import CrossSection, Error, Manifold

from gomp_data.errors import SourceError
from gomp_data.files import atomic_write_bytes, default_cache_dir

from .base import ObjectEntry, ObjectSpec, Progress

SEGMENTS = 64
"""Circular segments per full turn: a few hundred to a few thousand faces per round object."""


def box_solid(x: float, y: float, z: float) -> Manifold:
    """Axis-aligned box standing on z = 0, centred in x and y."""
    return Manifold.cube((x, y, z)).translate((-x / 2, -y / 2, 0.0))


def _revolve(profile: list[tuple[float, float]]) -> Manifold:
    """Solid of revolution about z from an (r, z) outline, counter-clockwise."""
    return CrossSection([profile]).revolve(circular_segments=SEGMENTS)


def _quarter_arc(r0: float, z0: float, r1: float, z1: float, n: int = 16) -> list[tuple[float, float]]:
    """Quarter ellipse from (r0, z0), leaving horizontally, to (r1, z1), arriving vertically."""
    t = np.linspace(0.0, math.pi / 2, n)
    return [(r0 + (r1 - r0) * math.sin(a), z0 + (z1 - z0) * (1 - math.cos(a))) for a in t]


def cracker_box(x: float, y: float, z: float) -> Manifold:
    return box_solid(x, y, z)


def book(x: float, y: float, z: float) -> Manifold:
    return box_solid(x, y, z)


def small_cube(size: float) -> Manifold:
    return box_solid(size, size, size)


def tissue_pack(x: float, y: float, z: float, corner: float) -> Manifold:
    """A soft pack: the hull of four vertical cylinders gives rounded vertical edges."""
    posts = [
        Manifold.cylinder(z, corner, circular_segments=SEGMENTS).translate((sx * (x / 2 - corner), sy * (y / 2 - corner), 0.0))
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]
    return Manifold.batch_hull(posts)


def soda_can(radius: float, height: float, top_radius: float, taper: float) -> Manifold:
    """Cylinder whose top narrows like a can's neck."""
    return _revolve([(0.0, 0.0), (radius, 0.0), (radius, height - taper), (top_radius, height), (0.0, height)])


def bottle(radius: float, body: float, shoulder: float, neck_radius: float, neck: float) -> Manifold:
    """Body cylinder, curved shoulder, neck."""
    top = body + shoulder + neck
    shoulder_arc = [(radius - (radius - neck_radius) * (1 - math.cos(a)), body + shoulder * math.sin(a))
                    for a in np.linspace(0.0, math.pi / 2, 12)]
    return _revolve([(0.0, 0.0), (radius, 0.0), *shoulder_arc, (neck_radius, top), (0.0, top)])


def bookend(width: float, depth: float, height: float, thickness: float) -> Manifold:
    """L shape: a base plate that goes under the books and an upright."""
    base = box_solid(depth, width, thickness)
    upright = box_solid(thickness, width, height).translate((-(depth - thickness) / 2, 0.0, 0.0))
    return base + upright


def cup(radius: float, height: float, wall: float, bottom: float) -> Manifold:
    """Open cylinder with a wall and a bottom."""
    return _revolve([(0.0, 0.0), (radius, 0.0), (radius, height), (radius - wall, height), (radius - wall, bottom), (0.0, bottom)])


def mug(radius: float, height: float, wall: float, bottom: float, handle_radius: float, handle_thickness: float) -> Manifold:
    """Open cup with a bottom and a half-torus handle whose ends sit inside the wall."""
    ring = CrossSection.circle(handle_thickness / 2, SEGMENTS // 4).translate((handle_radius, 0.0))
    half_torus = Manifold.revolve(ring, SEGMENTS, 180.0)  # in the xy plane, y >= 0
    handle = half_torus.rotate((90.0, 0.0, 0.0)).rotate((0.0, 90.0, 0.0))  # bulging towards +x
    return cup(radius, height, wall, bottom) + handle.translate((radius - wall / 2, 0.0, height / 2))


def bowl(radius: float, height: float, wall: float, foot_radius: float) -> Manifold:
    """Revolved profile: flat foot, curved wall rising to a vertical rim."""
    outer = _quarter_arc(foot_radius, 0.0, radius, height)
    inner = _quarter_arc(foot_radius, wall, radius - wall, height)
    return _revolve([(0.0, 0.0), *outer, *reversed(inner), (0.0, wall)])


def plate(radius: float, height: float, base: float, well_radius: float, rim: float) -> Manifold:
    """Flat disc whose edge rises to a rim."""
    return _revolve([(0.0, 0.0), (well_radius, 0.0), (radius, height - base), (radius, height),
                     (radius - rim, height), (well_radius - rim, base), (0.0, base)])


def wedge(length: float, width: float, height: float, tip: float) -> Manifold:
    """Door stop: a ramp from a thin tip up to a vertical back, extruded across its width."""
    side = CrossSection([[(0.0, 0.0), (length, 0.0), (length, tip), (0.0, height)]])
    solid = Manifold.extrude(side, width).rotate((90.0, 0.0, 0.0))  # profile now in xz, width along -y
    return solid.translate((-length / 2, width / 2, 0.0))


def dust_bin(x: float, y: float, z: float, wall: float) -> Manifold:
    """Open-top box: the cavity leaves a floor and four walls of thickness `wall`."""
    cavity = box_solid(x - 2 * wall, y - 2 * wall, z).translate((0.0, 0.0, wall))
    return box_solid(x, y, z) - cavity


def tube(radius: float, length: float, wall: float) -> Manifold:
    """A cardboard tube lying on its side along x."""
    shell = _revolve([(radius - wall, 0.0), (radius, 0.0), (radius, length), (radius - wall, length)])
    return shell.translate((0.0, 0.0, -length / 2)).rotate((0.0, 90.0, 0.0)).translate((0.0, 0.0, radius))


GENERATORS: dict[str, tuple[Callable[..., Manifold], dict[str, float]]] = {
    "book": (book, {"x": 0.15, "y": 0.23, "z": 0.03}),
    "bookend": (bookend, {"width": 0.14, "depth": 0.12, "height": 0.16, "thickness": 0.006}),
    "bottle": (bottle, {"radius": 0.035, "body": 0.15, "shoulder": 0.04, "neck_radius": 0.013, "neck": 0.03}),
    "bowl": (bowl, {"radius": 0.08, "height": 0.06, "wall": 0.004, "foot_radius": 0.04}),
    "cracker_box": (cracker_box, {"x": 0.16, "y": 0.06, "z": 0.21}),
    "dust_bin": (dust_bin, {"x": 0.22, "y": 0.16, "z": 0.26, "wall": 0.005}),
    "mug": (mug, {"radius": 0.041, "height": 0.095, "wall": 0.004, "bottom": 0.006,
                  "handle_radius": 0.028, "handle_thickness": 0.01}),
    "plate": (plate, {"radius": 0.1, "height": 0.02, "base": 0.005, "well_radius": 0.07, "rim": 0.004}),
    "small_cube": (small_cube, {"size": 0.05}),
    "soda_can": (soda_can, {"radius": 0.033, "height": 0.122, "top_radius": 0.027, "taper": 0.01}),
    "tissue_pack": (tissue_pack, {"x": 0.12, "y": 0.07, "z": 0.05, "corner": 0.012}),
    "tube": (tube, {"radius": 0.022, "length": 0.15, "wall": 0.002}),
    "wedge": (wedge, {"length": 0.15, "width": 0.05, "height": 0.035, "tip": 0.003}),
}


def obj_bytes(solid: Manifold) -> bytes:
    """OBJ text of a solid, identical for identical geometry (no timestamps, fixed precision)."""
    mesh = solid.to_mesh64()
    tri = trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts), process=False)
    return trimesh.exchange.obj.export_obj(tri, include_normals=False, include_color=False,
                                           include_texture=False, header=None).encode("utf-8")


def valid(solid: Manifold) -> bool:
    """A usable solid: no manifold3d error, not empty, positive volume."""
    return solid.status() == Error.NoError and not solid.is_empty() and solid.volume() > 0


def write_obj(path: Path, data: bytes) -> None:
    """Write an object's OBJ bytes, leaving an identical file (and its mtime) alone."""
    if not (path.is_file() and path.read_bytes() == data):
        atomic_write_bytes(path, data)


def build(object_id: str) -> Manifold:
    """The solid for one generator id, checked to be a valid, non-empty manifold."""
    generator, params = GENERATORS[object_id]
    solid = generator(**params)
    if not valid(solid):
        raise SourceError(f"{object_id}: generator produced an invalid solid ({solid.status().name})")
    return solid


class PrimitivesSource:
    """Procedural objects written as OBJ files under `<cache_dir>/primitives/`."""

    name = "primitives"

    def __init__(self, cache_dir: str | os.PathLike | None = None) -> None:
        self.root = Path(cache_dir if cache_dir is not None else default_cache_dir()) / "primitives"

    def entries(self) -> list[ObjectEntry]:
        return [ObjectEntry(object_id, True, None) for object_id in sorted(GENERATORS)]

    def fetch(self, object_id: str, progress: Progress | None = None) -> ObjectSpec:
        if object_id not in GENERATORS:
            raise SourceError(f"{object_id}: not a primitive (known: {', '.join(sorted(GENERATORS))})")
        data = obj_bytes(build(object_id))
        path = self.root / f"{object_id}.obj"
        write_obj(path, data)
        provenance = {"source": "primitives", "generator": object_id, "params": dict(GENERATORS[object_id][1])}
        return ObjectSpec(object_id, path, None, provenance)
