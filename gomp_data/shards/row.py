"""One object's shard row, assembled from its assets, grasps and references artifacts.

The row is written per object (as a one-row Parquet table) by the `shards` stage on a worker,
so the driver only concatenates rows: the surface samples and array conversions scale out with
the objects.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import trimesh

from gomp_data.grasps.artifacts import load_grasps, load_summary
from gomp_data.shards.schema import GRASP_ARRAYS, OBSERVATION_POINTS, REFERENCE_ARRAYS, SCHEMA, SURFACE_POINTS, dtype

ROW_FILE = "row.parquet"


def surface_samples(mesh: trimesh.Trimesh, seed: int) -> dict[str, np.ndarray]:
    """Area-uniform surface points with their face normals, and an independent observation sample."""
    points, faces = trimesh.sample.sample_surface(mesh, SURFACE_POINTS, seed=seed)
    observation, _ = trimesh.sample.sample_surface(mesh, OBSERVATION_POINTS, seed=seed + 1)
    return {"surface_points": points, "surface_normals": mesh.face_normals[faces], "observation_points": observation}


def _column(field: pa.Field, value) -> pa.Array:
    """A one-row column from a numpy value: arrays as their little-endian bytes or flattened."""
    kind = field.type
    if dtype(field) is not None:
        return pa.array([np.ascontiguousarray(value, dtype=dtype(field)).tobytes()], kind)
    if pa.types.is_fixed_size_list(kind):
        flat = np.asarray(value, dtype=np.float32).ravel()
        return pa.FixedSizeListArray.from_arrays(pa.array(flat, pa.float32()), type=kind)
    return pa.array([value], kind)


def object_row(assets: Path, grasps: Path, references: Path, rel_root: str, seed: int) -> pa.Table:
    """The row of one object; `rel_root` is the object's folder relative to the build folder."""
    meta = json.loads((Path(assets) / "meta.json").read_text())
    refs = json.loads((Path(references) / "references.json").read_text())
    labels = load_grasps(Path(grasps))
    sampler = load_summary(Path(grasps)).sampler
    mesh = trimesh.load(Path(assets) / "mesh.obj", force="mesh", process=False)
    free = ~labels["collision"]
    reference = {k: np.asarray([r[k] for r in refs["references"]]) for k in refs["references"][0]}
    values = {
        "object_id": meta["object_id"],
        "source": meta["source"].get("source", "unknown"),
        "provenance": json.dumps(meta["source"], sort_keys=True),
        "source_mesh_sha256": meta["source_mesh_sha256"],
        "mesh_sha256": meta["mesh_sha256"],
        "scale": meta["units_scale"],
        "mass": meta["mass"],
        "mass_source": meta["mass_source"],
        "com_in_source_frame": meta["com_in_source_frame"],
        "inertia": meta["inertia"],
        "bbox_min": meta["bbox_min"],
        "bbox_max": meta["bbox_max"],
        "keypoints": meta["keypoints"],
        **surface_samples(mesh, seed),
        "grasp_sampler": sampler,
        **{f"grasp_{name}": labels[name][free] for name in GRASP_ARRAYS},
        **{f"ref_{name}": reference[name] for name in REFERENCE_ARRAYS},
        "home": refs["home"],
        "table_friction": refs["table_friction"],
        "object_xml": f"{rel_root}/assets/object.xml",
        "object_usd": f"{rel_root}/assets/object.usd",
        "mesh_obj": f"{rel_root}/assets/mesh.obj",
        "hulls": [f"{rel_root}/assets/{h}" for h in meta["hull_files"]],
    }
    return pa.Table.from_arrays([_column(f, values[f.name]) for f in SCHEMA], schema=SCHEMA)


def write_row(table: pa.Table, out_dir: Path) -> None:
    pq.write_table(table, Path(out_dir) / ROW_FILE, compression="zstd")


def read_row(folder: Path) -> pa.Table:
    return pq.read_table(Path(folder) / ROW_FILE, schema=SCHEMA)
