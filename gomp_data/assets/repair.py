"""Load a mesh file and turn it into one watertight solid in metres, or say why it cannot be.

Every failure raises MeshError with a message that names the problem; fixes that change the
input (dropped slivers, rescaling, filled holes) are reported back so the stage can record them.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import manifold3d
import numpy as np
import trimesh

from gomp_data.errors import MeshError

UNIT_SCALES = {"m": 1.0, "cm": 0.01, "mm": 0.001}
MM_DETECT_EXTENT = 3.0
"""A model whose largest extent exceeds this many metres is taken to be in millimetres."""


@dataclass
class RepairReport:
    """What repair did to the input, for the stage record and the build log."""

    units_scale: float = 1.0
    warnings: list[str] = field(default_factory=list)
    dropped_components: int = 0
    dropped_faces: int = 0
    filled_holes: bool = False


def load_mesh(path: str | Path) -> trimesh.Trimesh:
    """Read any format trimesh knows as one triangle soup, ignoring materials and textures.

    Textures are irrelevant to geometry and a missing texture file must not fail the load;
    `process=False` keeps UV-seam duplicates, which `repair` merges by position.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"mesh file {path} does not exist")
    if path.stat().st_size == 0:
        raise MeshError(f"mesh file {path.name} is empty (0 bytes)")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = trimesh.load(path, force="mesh", process=False, skip_materials=True)
    except Exception as e:  # trimesh raises many types for unparsable input
        raise MeshError(f"could not parse {path.name} as a mesh: {type(e).__name__}: {e}") from e
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError(f"{path.name} contains no triangles")
    return trimesh.Trimesh(np.asarray(loaded.vertices, dtype=np.float64), np.asarray(loaded.faces), process=False)


def units_scale(mesh: trimesh.Trimesh, units: str = "auto") -> tuple[float, str | None]:
    """Scale factor to metres and a warning when it was guessed rather than given."""
    if units != "auto":
        if units not in UNIT_SCALES:
            raise MeshError(f"unknown units {units!r}; expected auto, {', '.join(UNIT_SCALES)}")
        return UNIT_SCALES[units], None
    extent = float(np.max(mesh.extents))
    if extent > MM_DETECT_EXTENT:
        return 0.001, f"largest extent {extent:.1f} > {MM_DETECT_EXTENT} m: assuming millimetres, scaled by 0.001"
    return 1.0, None


def _check_finite_and_solid(mesh: trimesh.Trimesh) -> None:
    bad = ~np.isfinite(mesh.vertices).all(axis=1)
    if bad.any():
        raise MeshError(f"{int(bad.sum())} of {len(mesh.vertices)} vertices have NaN or infinite coordinates")
    extents = mesh.extents
    if extents.min() <= 1e-6 * max(extents.max(), 1e-12):
        raise MeshError(f"mesh is flat (extents {np.round(extents, 6).tolist()} m): zero volume")


def _clean(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Merge vertices by position and drop degenerate, duplicate and unreferenced elements."""
    mesh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True, validate=True)
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise MeshError("every face is degenerate")
    return mesh


def _closed_components(mesh: trimesh.Trimesh, sliver_faces: int, report: RepairReport) -> list[manifold3d.Manifold] | None:
    """The parts of a mesh that manifold3d takes as it is (closed, consistently wound, every part
    facing outwards), slivers (by manifold3d's triangle count) dropped; None when it needs
    `_solid_components`. Most scans are such meshes, and this skips trimesh's split and per-part
    normal fixing (60 ms of a 16k-face scan)."""
    try:
        solid = trimesh_to_manifold(mesh)
    except MeshError:
        return None
    parts = solid.decompose()
    kept = [p for p in parts if p.num_tri() > sliver_faces]
    if not kept or any(p.volume() <= 0 for p in kept):  # e.g. a closed flat sheet: named there
        return None
    report.dropped_components += len(parts) - len(kept)
    report.dropped_faces += sum(p.num_tri() for p in parts) - sum(p.num_tri() for p in kept)
    return kept


def _solid_components(mesh: trimesh.Trimesh, sliver_faces: int, report: RepairReport) -> list[trimesh.Trimesh]:
    """Watertight parts of the mesh with outward normals; slivers and unclosable shells dropped."""
    parts = []
    total_area = mesh.area
    for comp in mesh.split(only_watertight=False):
        if len(comp.faces) <= sliver_faces:
            report.dropped_components += 1
            report.dropped_faces += len(comp.faces)
            continue
        if not comp.is_watertight:
            trimesh.repair.fill_holes(comp)
            report.filled_holes = True
        if not comp.is_watertight:
            if comp.area < 0.01 * total_area:
                report.dropped_components += 1
                report.dropped_faces += len(comp.faces)
                continue
            open_edges = len(trimesh.grouping.group_rows(comp.edges_sorted, require_count=1))
            raise MeshError(
                f"a shell of {len(comp.faces)} faces is open ({open_edges} boundary edges) and hole filling "
                "could not close it"
            )
        trimesh.repair.fix_normals(comp)
        parts.append(comp)
    if not parts:
        raise MeshError(f"no closed component with more than {sliver_faces} faces")
    return parts


def repair(mesh: trimesh.Trimesh, units: str = "auto", sliver_faces: int = 10) -> tuple[trimesh.Trimesh, RepairReport]:
    """One watertight, consistently oriented solid in metres.

    Components are united with manifold3d, which also resolves overlaps and self-intersections
    between parts (a handle pushed into a mug body becomes one closed surface).
    """
    report = RepairReport()
    _check_finite_and_solid(mesh)
    report.units_scale, warning = units_scale(mesh, units)
    if warning:
        report.warnings.append(warning)
    mesh = trimesh.Trimesh(mesh.vertices * report.units_scale, mesh.faces, process=False)
    mesh = _clean(mesh)
    solids = _closed_components(mesh, sliver_faces, report)
    if solids is None:
        solids = [trimesh_to_manifold(p) for p in _solid_components(mesh, sliver_faces, report)]
    union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add)
    result = manifold_to_trimesh(union)
    if result.volume <= 0 or len(result.faces) == 0:
        raise MeshError("the repaired solid has zero volume")
    return result, report


def manifold_to_trimesh(m: manifold3d.Manifold) -> trimesh.Trimesh:
    out = m.to_mesh()
    return trimesh.Trimesh(np.asarray(out.vert_properties[:, :3], dtype=np.float64), np.asarray(out.tri_verts), process=False)


def trimesh_to_manifold(mesh: trimesh.Trimesh) -> manifold3d.Manifold:
    """A manifold3d solid from a watertight trimesh; raises MeshError if manifold3d refuses it."""
    m = manifold3d.Manifold(
        manifold3d.Mesh(
            vert_properties=np.asarray(mesh.vertices, dtype=np.float32),
            tri_verts=np.asarray(mesh.faces, dtype=np.uint32),
        )
    )
    if m.status() != manifold3d.Error.NoError:
        raise MeshError(f"manifold3d rejected the mesh ({m.status()})")
    return m
