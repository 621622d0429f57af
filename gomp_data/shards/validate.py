"""Check a build's shards against their manifest, the schema and the physical invariants.

Every problem is one line that names the shard (and object) it is about, so `gomp-data
validate` can print them and exit 1. The checks: the manifest's checksums, sizes, row and row
group counts; the Parquet schema; array byte lengths that make whole items; per record, rigid transforms (orthonormal rotation with det +1,
bottom row 0 0 0 1), finite numbers, unit normals, equal per-grasp and per-reference lengths,
scores in [0, 1], and every reference resting on the table: its surface sample at z ≥ −tol and
its top-down grasp above z = 0.
"""

from __future__ import annotations

import hashlib
import posixpath

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gomp_data.shards.reader import GraspSets, item_shape, table_records
from gomp_data.shards.schema import POSE_COLUMNS, SCHEMA, dtype, shape
from gomp_data.sim.settle import TABLE_PENETRATION

TOLERANCE = 1e-4
"""Rotation orthonormality and normal length, for float32 values."""


def validate(url: str, storage_options: dict | None = None) -> list[str]:
    """Every problem found in the build at `url` (empty when it is valid)."""
    sets = GraspSets(url, storage_options)
    problems: list[str] = []
    for shard in sets.shards:
        problems += _check_shard(sets, shard)
    listed = [i for s in sets.shards for i in s["objects"]]
    duplicates = sorted({i for i in listed if listed.count(i) > 1})
    if duplicates:
        problems.append(f"manifest: objects in more than one shard: {', '.join(duplicates)}")
    for object_id, entry in sets.manifest["objects"].items():
        if entry["status"] == "ok" and object_id not in listed:
            problems.append(f"manifest: {object_id} is ok but in no shard")
    return problems


def _check_shard(sets: GraspSets, shard: dict) -> list[str]:
    path = shard["path"]
    try:
        data = sets.read_bytes(path)
    except OSError as e:
        return [f"{path}: cannot be read ({e})"]
    problems = []
    if len(data) != shard["bytes"]:
        problems.append(f"{path}: {len(data)} bytes, the manifest says {shard['bytes']}")
    digest = hashlib.sha256(data).hexdigest()
    if digest != shard["sha256"]:
        problems.append(f"{path}: sha256 {digest[:12]}… does not match the manifest's {shard['sha256'][:12]}…")
    try:
        file = pq.ParquetFile(pa.BufferReader(data))
        table = file.read()
    except (pa.ArrowException, OSError) as e:
        return problems + [f"{path}: not readable as Parquet ({e})"]
    if not table.schema.equals(SCHEMA, check_metadata=False):
        return problems + [f"{path}: schema differs from version {sets.manifest['schema_version']}"]
    if (table.num_rows, file.num_row_groups) != (shard["rows"], shard["row_groups"]):
        problems.append(f"{path}: {table.num_rows} rows in {file.num_row_groups} row groups, the manifest says "
                        f"{shard['rows']} in {shard['row_groups']}")
    ids = table.column("object_id").to_pylist()
    if ids != shard["objects"]:
        problems.append(f"{path}: objects {ids} differ from the manifest's {shard['objects']}")
    for row in range(table.num_rows):
        problems += [f"{path}: {ids[row]}: {p}" for p in _check_row(sets, table.slice(row, 1))]
    return problems


def _item_sizes(row: pa.Table) -> list[str]:
    """Array columns whose bytes do not make their shape: not a whole number of items for
    per-grasp and per-reference arrays, not the fixed size for the others."""
    bad = []
    for field in SCHEMA:
        if dtype(field) is None:
            continue
        dims = item_shape(field)
        per_item = dims[:1] == (-1,)
        size = int(np.prod(dims[1:] if per_item else dims, dtype=np.int64))
        length = len(row.column(field.name)[0].as_py()) // dtype(field).itemsize
        if (length % size) if per_item else (length != size):
            bad.append(f"{field.name} holds {length} values, not {'a multiple of ' if per_item else ''}{size}")
    return bad


def _check_row(sets: GraspSets, row: pa.Table) -> list[str]:
    """One row's problems; a row too broken to read as a record is one problem, not a crash."""
    bad = _item_sizes(row)
    if bad:
        return bad
    record = next(table_records(row))
    missing = [rel for rel in (record["object_xml"], record["object_usd"], record["mesh_obj"], *record["hulls"])
               if not sets.fs.exists(posixpath.join(sets.root, rel))]
    problems = [f"missing asset files: {', '.join(missing[:3])}"] if missing else []
    return problems + check_record(record)


def _rigid(T: np.ndarray) -> bool:
    """(N,4,4) all rigid transforms, to float32 precision."""
    R = T[:, :3, :3].astype(np.float64)
    orthonormal = np.abs(R.transpose(0, 2, 1) @ R - np.eye(3)).max(initial=0.0) < TOLERANCE
    proper = np.abs(np.linalg.det(R) - 1.0).max(initial=0.0) < TOLERANCE if len(R) else True
    return bool(orthonormal and proper and np.array_equal(T[:, 3], np.tile([0, 0, 0, 1], (len(T), 1))))


def check_record(record: dict) -> list[str]:
    """The invariants of one record, as problem strings."""
    problems = []
    for name, value in record.items():
        if isinstance(value, (np.ndarray, np.generic)) and value.dtype.kind == "f" and not np.isfinite(value).all():
            problems.append(f"{name} has non-finite values")
    lengths = {}
    for field in SCHEMA:
        dims = shape(field)
        if dims and isinstance(dims[0], str):
            lengths.setdefault(dims[0], {})[field.name] = len(record[field.name])
    for group, by_column in lengths.items():
        if len(set(by_column.values())) > 1:
            return problems + [f"{group} columns differ in length: {by_column}"]
    for name in POSE_COLUMNS:
        if not _rigid(record[name]):
            problems.append(f"{name}: not a rigid transform (rotation not orthonormal with det +1, or bottom row not 0 0 0 1)")
    if np.abs(np.linalg.norm(record["surface_normals"], axis=1) - 1).max() > TOLERANCE:
        problems.append("surface_normals are not unit length")
    score = record["grasp_score"]
    if score.size and (score.min() < 0 or score.max() > 1):
        problems.append("grasp_score outside [0, 1]")
    if np.any(score[~record["grasp_success"]] != 0):
        problems.append("a failed grasp has a non-zero score")
    if not record["ref_T_world_obj"].size:
        problems.append("no references")
    points = record["surface_points"]
    for i, T in enumerate(record["ref_T_world_obj"]):
        lowest = float((points @ T[:3, :3].T + T[:3, 3])[:, 2].min())
        if lowest < -TABLE_PENETRATION:
            problems.append(f"reference {i}: surface {-lowest * 1000:.1f} mm below the table (z < 0)")
    below = np.flatnonzero(record["ref_T_world_grasp"][:, 2, 3] <= 0)
    if below.size:
        problems.append(f"references {below.tolist()}: grasp frame at z ≤ 0")
    if record["mass"] <= 0:
        problems.append(f"mass {record['mass']} ≤ 0")
    return problems
