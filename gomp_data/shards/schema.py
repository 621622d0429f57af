"""The shard schema: one Parquet row per object, versioned.

Small fixed arrays (inertia, box, keypoints) are `fixed_size_list<float32, n>`, which SQL reads
as lists. The bulk of a row (the surface samples, and every per-grasp and per-reference array)
is one `binary` value per row holding the array's little-endian bytes, with its dtype and
shape in the field metadata: Parquet stores a list with two level values per element, and
decoding those was most of the read time (list 3,400 rows/s, binary 8,500 rows/s on one core,
YCB shards). Per-item shapes start with the name of the count ("grasps" or "references") the
row's array length is a multiple of, equal across that group's columns in a row.
Poses are 4×4 float32, row-major (DESIGN.md conventions). The README documents every column.
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa

MANIFEST = "manifest.json"
"""The build's manifest, beside the shards' folder (`writer.write_manifest`)."""
SCHEMA_VERSION = 2
"""2: sample clouds and per-item arrays as binary (1 stored them as Parquet lists)."""
SURFACE_POINTS = 1000
"""Grasp-processing points (paper, appendix table): surface points with normals."""
OBSERVATION_POINTS = 512
"""Policy observation points (paper, appendix table)."""

F32 = pa.float32()


def _values(kind: pa.DataType) -> pa.Field:
    """List elements are never null: without definition levels Parquet decodes them 1.4× faster."""
    return pa.field("element", kind, nullable=False)


def _fixed(name: str, *shape: int, doc: str) -> pa.Field:
    size = 1
    for s in shape:
        size *= s
    return pa.field(name, pa.list_(_values(F32), size), nullable=False, metadata={"shape": json.dumps(list(shape)), "doc": doc})


def _array(name: str, dtype: str, *shape, doc: str) -> pa.Field:
    """An array stored as its little-endian bytes, one binary value per row."""
    meta = {"doc": doc, "shape": json.dumps(list(shape)), "dtype": np.dtype(dtype).newbyteorder("<").str}
    return pa.field(name, pa.binary(), nullable=False, metadata=meta)


def _per_item(name: str, dtype: str, *shape: int, doc: str) -> pa.Field:
    """An array of one item of `shape` per grasp or reference (which, from the name's prefix)."""
    return _array(name, dtype, "grasps" if name.startswith("grasp_") else "references", *shape, doc=doc)


def _scalar(name: str, kind: pa.DataType, doc: str) -> pa.Field:
    return pa.field(name, kind, nullable=False, metadata={"doc": doc})


FIELDS = [
    _scalar("object_id", pa.string(), "Object id, unique within the build."),
    _scalar("source", pa.string(), "Object source: ycb, primitives, procedural, or folder."),
    _scalar("provenance", pa.string(), "JSON: where the mesh came from (URL, archive, member, licence)."),
    _scalar("source_mesh_sha256", pa.string(), "sha256 of the source mesh file."),
    _scalar("mesh_sha256", pa.string(), "sha256 of the repaired mesh.obj."),
    _scalar("scale", F32, "Factor applied to the source mesh's units to get metres."),
    _scalar("mass", F32, "kg."),
    _scalar("mass_source", pa.string(), "catalogue or density."),
    _fixed("com_in_source_frame", 3, doc="Centre of mass in the (scaled) source mesh frame; the object frame's origin."),
    _fixed("inertia", 3, 3, doc="Inertia tensor about the centre of mass, object frame (kg m²)."),
    _fixed("bbox_min", 3, doc="Object-frame axis-aligned bounding box, min corner (m)."),
    _fixed("bbox_max", 3, doc="Object-frame axis-aligned bounding box, max corner (m)."),
    _fixed("keypoints", 8, 3, doc="The 8 bounding-box corners (paper eq. 2)."),
    _array("surface_points", "f4", SURFACE_POINTS, 3, doc="Area-uniform surface sample, object frame."),
    _array("surface_normals", "f4", SURFACE_POINTS, 3, doc="Outward unit normals of surface_points."),
    _array("observation_points", "f4", OBSERVATION_POINTS, 3, doc="Area-uniform surface sample for policy observations."),
    _scalar("grasp_sampler", pa.string(), "What proposed the grasps: analytic (antipodal) or se3dif (the diffusion sampler)."),
    _per_item("grasp_T_obj_grasp", "f4", 4, 4, doc="Collision-free grasps, gripper frame in the object frame."),
    _per_item("grasp_width", "f4", doc="Object width between the contacts (analytic), or the finger opening the trial ended with (se3dif) (m)."),
    _per_item("grasp_success", "?", doc="The MuJoCo trial held the object through lift and shaking."),
    _per_item("grasp_score", "f4", doc="1 for no slip during shaking, towards 0 with slip; 0 when failed."),
    _per_item("grasp_closing_linear", "f4", doc="Object displacement while closing (m)."),
    _per_item("grasp_closing_angular", "f4", doc="Object rotation while closing (rad)."),
    _per_item("grasp_shaking_linear", "f4", doc="Slip in the hand while shaking (m)."),
    _per_item("grasp_shaking_angular", "f4", doc="Rotational slip in the hand while shaking (rad)."),
    _per_item("grasp_final_opening", "f4", doc="Finger opening at the end of the trial (m)."),
    _per_item("ref_T_world_obj", "f4", 4, 4, doc="Reference poses: object on the table after settling."),
    _per_item("ref_T_obj_grasp", "f4", 4, 4, doc="Each reference's top-down grasp in the object frame."),
    _per_item("ref_T_world_grasp", "f4", 4, 4, doc="Each reference's top-down grasp in the world frame."),
    _per_item("ref_drift_m", "f4", doc="How far the object moved while settling (m)."),
    _per_item("ref_drift_rad", "f4", doc="How far the object turned while settling (rad)."),
    _per_item("ref_linvel", "f4", doc="Linear speed at the end of settling (m/s)."),
    _per_item("ref_angvel", "f4", doc="Angular speed at the end of settling (rad/s)."),
    _per_item("ref_trial_success", "?", doc="The re-grasp trial in the settled pose succeeded."),
    _fixed("home", 3, doc="Top-down gripper home position the references were inverted under (m)."),
    _scalar("table_friction", F32, "Table friction used for settling."),
    _scalar("object_xml", pa.string(), "MJCF path relative to the build folder."),
    _scalar("object_usd", pa.string(), "USD path relative to the build folder."),
    _scalar("mesh_obj", pa.string(), "Repaired mesh path relative to the build folder."),
    pa.field("hulls", pa.list_(_values(pa.string())), nullable=False, metadata={"doc": "Convex hull OBJ paths relative to the build folder."}),
]

SCHEMA = pa.schema(FIELDS, metadata={"gomp_data.schema_version": str(SCHEMA_VERSION)})
"""The schema of every shard (the version is in the schema metadata and the manifest)."""


def shape(field: pa.Field) -> list:
    """The per-row array shape of a column ("grasps" or "references" for the varying length); [] for scalars."""
    return json.loads(field.metadata.get(b"shape", b"[]")) if field.metadata else []


def dtype(field: pa.Field) -> np.dtype | None:
    """The numpy dtype of an array stored as bytes; None for other columns."""
    return np.dtype(field.metadata[b"dtype"].decode()) if field.metadata and b"dtype" in field.metadata else None


GRASP_ARRAYS = tuple(f.name.removeprefix("grasp_") for f in FIELDS if shape(f)[:1] == ["grasps"])
"""The per-grasp arrays of a row, named as the grasps stage's artifacts (`grasp_` + name here)."""
REFERENCE_ARRAYS = tuple(f.name.removeprefix("ref_") for f in FIELDS if shape(f)[:1] == ["references"])
"""The per-reference arrays of a row, named as in `references.json` (`ref_` + name here)."""
POSE_COLUMNS = tuple(f.name for f in FIELDS if shape(f)[-2:] == [4, 4])
