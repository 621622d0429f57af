"""Write the shards and the manifest of a build from the per-object rows.

`OUT/graspsets/shard-NNNNN.parquet` holds `objects_per_shard` rows in object-id order; each
shard is written to a temporary name and renamed, and the manifest is written last. A shard
whose rows have not changed (same row cache keys) and whose bytes still match the manifest is
left alone, so rerunning a finished build rewrites nothing.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from gomp_data.files import atomic_write_bytes, atomic_write_json, canonical_json, sha256_file
from gomp_data.shards.row import read_row
from gomp_data.shards.schema import MANIFEST, SCHEMA, SCHEMA_VERSION, dtype

SHARD_DIR = "graspsets"
ROW_GROUP_SIZE = 32
"""Rows per Parquet row group: the unit readers split across workers and ranks. Decoding a row
group costs a fixed amount per column (42 of them) besides its bytes: on the YCB shards 32 rows
read 1.2–1.6× faster than 16 (64: a little faster still, but too coarse to share a small build
between two workers)."""
DICTIONARY_COLUMNS = [f.name for f in SCHEMA if pa.types.is_string(f.type)]
"""Dictionary encoding only where values repeat: on float arrays it made shards 1.5× larger and
reads 2× slower."""


def _compression() -> dict[str, str]:
    """zstd for every column but the float arrays, which are stored plain: on the YCB shards
    zstd saved 21% of their bytes and made reading them 2.3× slower (README, "Shards")."""
    sink = pa.BufferOutputStream()
    pq.write_table(SCHEMA.empty_table(), sink)
    schema = pq.ParquetFile(pa.BufferReader(sink.getvalue())).schema
    columns = [schema.column(i) for i in range(len(schema))]

    def floats(column) -> bool:
        kind = dtype(SCHEMA.field(column.path.split(".")[0]))
        return column.physical_type == "FLOAT" or (kind is not None and kind.kind == "f")

    return {c.path: "none" if floats(c) else "zstd" for c in columns}


COMPRESSION = _compression()


@dataclass(frozen=True)
class Row:
    object_id: str
    folder: Path
    """The object's `shards` stage artifact folder (holds row.parquet)."""
    key: str
    """The cache key of that stage: the row's content is a function of it."""


def shard_path(index: int) -> str:
    return f"{SHARD_DIR}/shard-{index:05d}.parquet"


def _shard_key(rows: Sequence[Row]) -> str:
    payload = {"schema": SCHEMA_VERSION, "row_group_size": ROW_GROUP_SIZE, "rows": [[r.object_id, r.key] for r in rows]}
    return hashlib.sha256(canonical_json(payload).encode()).hexdigest()


def encode_shard(rows: Sequence[Row]) -> bytes:
    """The Parquet bytes of one shard: the same rows give the same bytes (no timestamps)."""
    table = pa.concat_tables([read_row(r.folder) for r in rows])
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression=COMPRESSION, row_group_size=ROW_GROUP_SIZE, use_dictionary=DICTIONARY_COLUMNS,
                   write_statistics=False)
    return sink.getvalue().to_pybytes()


def read_manifest(out: Path) -> dict | None:
    try:
        return json.loads((Path(out) / MANIFEST).read_text())
    except (OSError, ValueError):
        return None


def write_shards(out: Path, rows: Sequence[Row], objects_per_shard: int) -> list[dict]:
    """Write (or keep) every shard and return their manifest entries; stale shards are removed."""
    out = Path(out)
    rows = sorted(rows, key=lambda r: r.object_id)
    previous = {s["path"]: s for s in (read_manifest(out) or {}).get("shards", [])}
    (out / SHARD_DIR).mkdir(parents=True, exist_ok=True)
    for leftover in (out / SHARD_DIR).glob(".shard-*.tmp"):
        leftover.unlink()
    entries = []
    for index, start in enumerate(range(0, len(rows), objects_per_shard)):
        chunk = rows[start:start + objects_per_shard]
        path, key = shard_path(index), _shard_key(chunk)
        old = previous.get(path)
        if old and old["key"] == key and (out / path).is_file() and sha256_file(out / path) == old["sha256"]:
            entries.append(old)
            continue
        data = encode_shard(chunk)
        atomic_write_bytes(out / path, data)
        entries.append({"path": path, "key": key, "sha256": hashlib.sha256(data).hexdigest(), "rows": len(chunk),
                        "row_groups": pq.ParquetFile(pa.BufferReader(data)).num_row_groups, "bytes": len(data),
                        "objects": [r.object_id for r in chunk]})
    kept = {e["path"] for e in entries}
    for stale in (out / SHARD_DIR).glob("shard-*.parquet"):
        if f"{SHARD_DIR}/{stale.name}" not in kept:
            stale.unlink()
    return entries


def write_manifest(out: Path, build: dict, shards: list[dict], objects: dict[str, dict], code_version: str,
                   library_versions: dict[str, str]) -> dict:
    """The manifest: what was built with what, where each object's row is, and why others are missing."""
    manifest = {
        "format": "gomp-data graspable sets",
        "schema_version": SCHEMA_VERSION,
        "code_version": code_version,
        "library_versions": library_versions,
        "build": build,
        "shards": shards,
        "objects": dict(sorted(objects.items())),
        "totals": {
            "objects": len(objects),
            "in_shards": sum(s["rows"] for s in shards),
            **{status: sum(o["status"] == status for o in objects.values()) for status in ("ok", "rejected", "failed", "unavailable")},
        },
    }
    atomic_write_json(Path(out) / MANIFEST, manifest)
    return manifest
