"""A folder of meshes as a user brings them: shapes neither YCB nor the built-in primitives have,
in millimetres, in three formats, made with manifold3d.

    .venv/bin/python benchmarks/user_meshes.py DIR

Writes DIR/<name>.{stl,ply,obj}: a hex nut, a T-pipe fitting, a mallet, a dumbbell, an L-bracket
with a hole, a cross-shaped knob, a trapezoid prism and a ring. `gomp-data build --objects DIR`
reads them with `--units auto` (larger than 3 m: millimetres). They are the "meshes given as a
folder" that BENCHMARKS.md (issue 17) builds with the sampler and with the analytic annotator.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import trimesh
from manifold3d import CrossSection, Manifold

SEGMENTS = 48


def _cylinder(height: float, radius: float) -> Manifold:
    return Manifold.cylinder(height, radius, circular_segments=SEGMENTS)


def hex_nut() -> Manifold:
    hexagon = CrossSection.circle(13.0, circular_segments=6).extrude(10.0)
    return hexagon - _cylinder(12.0, 6.0).translate((0, 0, -1.0))


def tee_fitting() -> Manifold:
    run = _cylinder(70.0, 14.0).rotate((0, 90, 0)).translate((-35.0, 0, 0))
    branch = _cylinder(35.0, 14.0).rotate((-90, 0, 0))
    bore = _cylinder(72.0, 10.0).rotate((0, 90, 0)).translate((-36.0, 0, 0)) + _cylinder(37.0, 10.0).rotate((-90, 0, 0))
    return run + branch - bore


def mallet() -> Manifold:
    head = _cylinder(90.0, 22.0).rotate((0, 90, 0)).translate((-45.0, 0, 0))
    handle = _cylinder(180.0, 9.0).rotate((90, 0, 0))
    return head + handle


def dumbbell() -> Manifold:
    bar = _cylinder(120.0, 12.0).rotate((0, 90, 0)).translate((-60.0, 0, 0))
    weights = [Manifold.cube((24.0, 56.0, 56.0), center=True).translate((x, 0, 0)) for x in (-48.0, 48.0)]
    return bar + weights[0] + weights[1]


def l_bracket() -> Manifold:
    base = Manifold.cube((60.0, 40.0, 6.0))
    upright = Manifold.cube((6.0, 40.0, 50.0))
    hole = _cylinder(8.0, 6.0).translate((35.0, 20.0, -1.0))
    return base + upright - hole


def cross_knob() -> Manifold:
    arms = Manifold.cube((60.0, 16.0, 20.0), center=True) + Manifold.cube((16.0, 60.0, 20.0), center=True)
    return arms + _cylinder(30.0, 8.0).translate((0, 0, 10.0))


def trapezoid_prism() -> Manifold:
    profile = CrossSection([[(-35.0, 0.0), (35.0, 0.0), (20.0, 30.0), (-20.0, 30.0)]])
    return profile.extrude(45.0)


def ring() -> Manifold:
    return _cylinder(25.0, 40.0) - _cylinder(27.0, 33.0).translate((0, 0, -1.0))


SHAPES = {"hex_nut": (hex_nut, "stl"), "tee_fitting": (tee_fitting, "ply"), "mallet": (mallet, "obj"),
          "dumbbell": (dumbbell, "stl"), "l_bracket": (l_bracket, "ply"), "cross_knob": (cross_knob, "obj"),
          "trapezoid_prism": (trapezoid_prism, "stl"), "ring": (ring, "ply")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    args = parser.parse_args()
    args.folder.mkdir(parents=True, exist_ok=True)
    for name, (make, fmt) in SHAPES.items():
        mesh = make().to_mesh()
        solid = trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts))
        assert solid.is_watertight and math.isfinite(solid.volume) and solid.volume > 0, name
        solid.export(args.folder / f"{name}.{fmt}")
        print(f"{name}.{fmt}: {solid.extents.round(1).tolist()} mm, {len(solid.faces)} faces")


if __name__ == "__main__":
    main()
