"""The assets of one object: repaired mesh, convex hulls, MJCF, USD and meta.json in one folder."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from gomp_data.assets.decompose import DecompositionParams, decompose
from gomp_data.assets.mjcf import write_mjcf
from gomp_data.assets.repair import load_mesh, repair
from gomp_data.assets.usd import write_usd
from gomp_data.files import atomic_write_bytes, atomic_write_json, sha256_file
from gomp_data.geometry import bbox_keypoints

DEFAULT_DENSITY = 500.0
"""kg/m³ when the catalogue has no mass: between ACRONYM's 150 and solid wood; --density overrides."""


@dataclass(frozen=True)
class AssetParams:
    units: str = "auto"
    density: float = DEFAULT_DENSITY
    sliver_faces: int = 10
    decomposition: DecompositionParams = field(default_factory=DecompositionParams)

    def to_dict(self) -> dict:
        return {
            "units": self.units,
            "density": self.density,
            "sliver_faces": self.sliver_faces,
            "decomposition": self.decomposition.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "AssetParams":
        """The inverse of `to_dict`: stage records keep parameters as JSON."""
        d = dict(d)
        return cls(decomposition=DecompositionParams.from_dict(d.pop("decomposition", {})), **d)


def _export_obj(mesh: trimesh.Trimesh, path: Path) -> None:
    """Positions (to 10 nm) and triangles only, formatted in one call: trimesh's exporter takes
    twice as long on a 16k-face scan."""
    text = ("v %.8f %.8f %.8f\n" * len(mesh.vertices)) % tuple(np.asarray(mesh.vertices).ravel())
    text += ("f %d %d %d\n" * len(mesh.faces)) % tuple((np.asarray(mesh.faces) + 1).ravel())
    atomic_write_bytes(path, text.encode("ascii"))


def mass_properties(mesh: trimesh.Trimesh, mass: float | None, density: float) -> tuple[float, str, np.ndarray]:
    """Mass (catalogue value if known, else density × volume), where it came from, and the inertia
    tensor about the centre of mass at that mass, assuming uniform density."""
    volume = float(mesh.volume)
    if mass is None:
        mass, origin = density * volume, "density"
    else:
        origin = "catalogue"
    unit_density_inertia = np.asarray(mesh.mass_properties.inertia) / mesh.density
    return float(mass), origin, unit_density_inertia * (mass / volume)


def build_assets(
    mesh_path: str | Path,
    out_dir: str | Path,
    *,
    object_id: str,
    mass: float | None,
    provenance: dict,
    params: AssetParams = AssetParams(),
    seed: int = 0,
) -> tuple[dict, dict]:
    """Write every asset of one object into `out_dir`; return meta.json's content and the
    seconds spent per step (kept out of meta.json, which must not change between runs)."""
    out_dir = Path(out_dir)
    clock = time.perf_counter()
    raw = load_mesh(mesh_path)
    mesh, report = repair(raw, units=params.units, sliver_faces=params.sliver_faces)
    com_in_source = np.asarray(mesh.center_mass, dtype=np.float64)
    mesh.apply_translation(-com_in_source)
    mass, mass_origin, inertia = mass_properties(mesh, mass, params.density)
    timings = {"repair": time.perf_counter() - clock}

    clock = time.perf_counter()
    decomposition = decompose(mesh, params.decomposition, seed=seed)
    timings["decompose"] = time.perf_counter() - clock
    timings["decompose_attempts"] = decomposition.seconds
    clock = time.perf_counter()
    hull_files = [f"hulls/hull_{i:03d}.obj" for i in range(len(decomposition.hulls))]
    _export_obj(mesh, out_dir / "mesh.obj")
    for name, hull in zip(hull_files, decomposition.hulls):
        _export_obj(hull, out_dir / name)
    hull_volumes = [float(h.volume) for h in decomposition.hulls]
    com = np.zeros(3)
    write_mjcf(out_dir / "object.xml", object_id, "mesh.obj", hull_files, mass, com, inertia, hull_volumes)
    write_usd(out_dir / "object.usd", object_id, mesh, decomposition.hulls, mass, com, inertia)

    bbox_min, bbox_max = mesh.bounds
    meta = {
        "object_id": object_id,
        "source": provenance,
        "source_mesh_sha256": sha256_file(mesh_path),
        "mesh_sha256": sha256_file(out_dir / "mesh.obj"),
        "units_scale": report.units_scale,
        "mass": mass,
        "mass_source": mass_origin,
        "density": mass / float(mesh.volume),
        "volume": float(mesh.volume),
        "com": com.tolist(),
        "com_in_source_frame": com_in_source.tolist(),
        "inertia": inertia.tolist(),
        "bbox_min": bbox_min.tolist(),
        "bbox_max": bbox_max.tolist(),
        "keypoints": bbox_keypoints(bbox_min, bbox_max).tolist(),
        "faces": int(len(mesh.faces)),
        "hull_count": len(hull_files),
        "hull_max_vertices": max(len(h.vertices) for h in decomposition.hulls),
        "hull_files": hull_files,
        "fidelity": decomposition.fidelity.to_dict() | {"meets_target": decomposition.meets_target},
        "decomposition": {
            "threshold": decomposition.threshold,
            "trimmed": decomposition.trimmed,
            "apart": decomposition.apart,
            "attempts": decomposition.attempts,
        },
        "repair": {
            "dropped_components": report.dropped_components,
            "dropped_faces": report.dropped_faces,
            "filled_holes": report.filled_holes,
        },
        "warnings": report.warnings
        + ([] if decomposition.meets_target else ["collision hulls miss the fidelity target (see fidelity)"]),
    }
    atomic_write_json(out_dir / "meta.json", meta)
    timings["write"] = time.perf_counter() - clock
    return meta, timings
