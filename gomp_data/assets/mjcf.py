"""MJCF writer for one object: a free body whose inertia is given explicitly.

The body's inertia comes from the repaired mesh (passed in), not from the hulls: overlapping
hulls would count shared volume twice. The visual geom carries no mass (obj2mjcf leaves mass on
it and so doubles the body's mass); the collision hulls share the mass in proportion to their
volumes, so the body keeps its mass if a user switches `inertiafromgeom` on.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gomp_data.files import atomic_write_text


def _num(x: float) -> str:
    """Shortest repr that round-trips, so the file is exact and deterministic."""
    return repr(float(x))


def _nums(xs) -> str:
    return " ".join(_num(x) for x in xs)


def fullinertia(inertia: np.ndarray) -> list[float]:
    """The tensor in MuJoCo's `fullinertia` order: ixx iyy izz ixy ixz iyz."""
    i = np.asarray(inertia, dtype=np.float64)
    if i.shape != (3, 3) or not np.allclose(i, i.T, rtol=1e-9, atol=0.0):
        raise ValueError(f"inertia must be a symmetric 3x3 tensor, got {i.tolist()}")
    return [i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]]


def hull_masses(mass: float, hull_volumes: Sequence[float]) -> list[float]:
    """Split `mass` by volume; the last hull takes the rounding remainder so the sum is `mass`."""
    v = np.asarray(hull_volumes, dtype=np.float64)
    if v.size == 0 or not np.all(v > 0):
        raise ValueError(f"hull volumes must be positive, got {list(hull_volumes)}")
    shares = [float(mass * x / v.sum()) for x in v[:-1]]
    return shares + [float(mass) - sum(shares)]


def mjcf_element(
    object_id: str,
    mesh_file: str,
    hull_files: Sequence[str],
    mass: float,
    com,
    inertia: np.ndarray,
    hull_volumes: Sequence[float],
) -> ET.Element:
    """The `<mujoco>` tree; file paths are relative to the folder the XML is written to."""
    if len(hull_files) != len(hull_volumes):
        raise ValueError(f"{len(hull_files)} hull files but {len(hull_volumes)} hull volumes")
    if not mass > 0:
        raise ValueError(f"mass must be positive, got {mass}")
    root = ET.Element("mujoco", model=object_id)
    ET.SubElement(root, "compiler", angle="radian", meshdir=".")
    asset = ET.SubElement(root, "asset")
    hull_names = [f"hull_{k:03d}" for k in range(len(hull_files))]
    ET.SubElement(asset, "mesh", name="visual", file=mesh_file)
    for name, file in zip(hull_names, hull_files):
        ET.SubElement(asset, "mesh", name=name, file=file)
    body = ET.SubElement(ET.SubElement(root, "worldbody"), "body", name=object_id)
    ET.SubElement(body, "freejoint", name=f"{object_id}_free")
    ET.SubElement(
        body,
        "inertial",
        pos=_nums(np.asarray(com, dtype=np.float64).reshape(3)),
        mass=_num(mass),
        fullinertia=_nums(fullinertia(inertia)),
    )
    ET.SubElement(
        body, "geom", name="visual", type="mesh", mesh="visual",
        mass="0", contype="0", conaffinity="0", group="2",
    )
    for name, m in zip(hull_names, hull_masses(mass, hull_volumes)):
        ET.SubElement(body, "geom", name=name, type="mesh", mesh=name, mass=_num(m), group="3")
    return root


def write_mjcf(
    path: Path,
    object_id: str,
    mesh_file: str,
    hull_files: list[str],
    mass: float,
    com,
    inertia: np.ndarray,
    hull_volumes: list[float],
) -> None:
    """Write `object.xml` atomically (mesh paths relative to `path`'s folder)."""
    root = mjcf_element(object_id, mesh_file, hull_files, mass, com, inertia, hull_volumes)
    ET.indent(root, space="  ")
    atomic_write_text(path, ET.tostring(root, encoding="unicode") + "\n")
