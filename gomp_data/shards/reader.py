"""Read a build's graspable sets from a local folder or any fsspec URL (http(s)://, s3://, gs://,
file://, memory://).

Records are dicts of numpy arrays shaped as the schema's field metadata says, built per row
group by slicing whole columns, so reading costs little more than Parquet decoding. A record's
assets (MJCF, mesh, hulls) are files of the build; `local_assets` gives them as a local folder,
fetched once into the download cache when the build is remote.
"""

from __future__ import annotations

import contextlib
import json
import os
import posixpath
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from collections.abc import Iterator, Sequence
from pathlib import Path

import fsspec
from fsspec.implementations.local import LocalFileSystem
from fsspec.registry import known_implementations
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gomp_data.errors import ConfigError, GompDataError
from gomp_data.files import canonical_json, default_cache_dir, replace_dir, sha256_bytes, sha256_file
from gomp_data.shards.schema import MANIFEST, SCHEMA, SCHEMA_VERSION, dtype, shape
from gomp_data.splits import SPLIT_FILE, Split, parse_split

Record = dict


class ShardError(GompDataError):
    """A build folder without a readable manifest, or with a schema this code does not know."""


def _fixed(dims: list):
    return lambda array, n: list(array.flatten().to_numpy().reshape(n, *dims))


def item_shape(field: pa.Field) -> tuple:
    """The numpy shape of one row's value of an array column: -1 first for per-item arrays."""
    dims = shape(field)
    return (-1, *dims[1:]) if dims and isinstance(dims[0], str) else tuple(dims)


def binary_values(array: pa.BinaryArray, kind: np.dtype) -> tuple[np.ndarray, np.ndarray]:
    """All rows' values of a bytes column as one read-only numpy view of its data buffer (no
    copy), and the n + 1 row boundaries in values."""
    _, offsets, data = array.buffers()
    ends = np.frombuffer(offsets, np.int32, len(array) + 1, array.offset * 4)
    count = int(ends[-1] - ends[0]) // kind.itemsize
    values = np.frombuffer(data, kind, count, int(ends[0])) if count else np.empty(0, kind)
    return values, (ends - ends[0]) // kind.itemsize


def _bytes(field: pa.Field):
    """A bytes column as one numpy view per row, shaped as the schema says."""
    kind, dims = dtype(field), item_shape(field)

    def convert(array: pa.BinaryArray, n: int) -> list:
        values, ends = binary_values(array, kind)
        return [values[ends[i]:ends[i + 1]].reshape(dims) for i in range(n)]

    return convert


def _converter(field: pa.Field):
    """How a column becomes one value per row: numpy views of the flat buffers for arrays."""
    kind = field.type
    if dtype(field) is not None:
        return _bytes(field)
    if pa.types.is_fixed_size_list(kind):
        return _fixed(shape(field))
    if pa.types.is_floating(kind):
        return lambda array, n: list(array.to_numpy())
    return lambda array, n: array.to_pylist()


CONVERTERS = {field.name: _converter(field) for field in SCHEMA}


def one_array(column: pa.ChunkedArray) -> pa.Array:
    """A column as one array, copied only when it has several chunks (`combine_chunks` always
    copies: on the YCB shards that was a third of the conversion time)."""
    return column.chunk(0) if column.num_chunks == 1 else column.combine_chunks()


def table_records(table: pa.Table) -> Iterator[Record]:
    """Rows of a shard table as records (numpy arrays for array columns)."""
    names, n = table.column_names, table.num_rows
    columns = [CONVERTERS[name](one_array(table.column(name)), n) for name in names]
    for values in zip(*columns):
        yield dict(zip(names, values))


class GraspSets:
    """A built dataset: its manifest and shards. `len()` is the number of object records."""

    def __init__(self, url: str, storage_options: dict | None = None) -> None:
        self.url = str(url) if "://" in str(url) else os.path.abspath(url)
        """Where the build is, absolute when local, so a checkpoint can name it."""
        self.fs, self.root = filesystem(str(url), storage_options)
        self._shard_bytes: dict[int, bytes] = {}
        try:
            self.manifest = json.loads(self.read_bytes(MANIFEST))
        except (ShardError, ValueError) as e:
            raise ShardError(f"{url}: no readable {MANIFEST} ({e}); is this a gomp-data build folder?") from e
        version = self.manifest.get("schema_version")
        if version != SCHEMA_VERSION:
            raise ShardError(f"{url}: shard schema version {version}, this code reads version {SCHEMA_VERSION}")

    @property
    def shards(self) -> list[dict]:
        return self.manifest["shards"]

    @property
    def object_ids(self) -> list[str]:
        return [i for s in self.shards for i in s["objects"]]

    def __len__(self) -> int:
        return sum(s["rows"] for s in self.shards)

    def read_bytes(self, rel: str) -> bytes:
        """A file of the build, whole, by its path relative to the build folder; ShardError naming
        it when it cannot be read. One plain GET over HTTP, where `python -m http.server` and
        other static servers answer no range requests."""
        try:
            return self.fs.cat_file(posixpath.join(self.root, rel))
        except Exception as e:  # each fsspec backend raises its own (OSError, aiohttp's, botocore's)
            raise ShardError(f"{self.url}: {rel} cannot be read ({type(e).__name__}: {e})") from e

    @contextlib.contextmanager
    def parquet(self, shard: int) -> Iterator[pq.ParquetFile]:
        """One shard (closed on leaving the block). A local shard is opened by pyarrow itself
        (reading through a Python file object was 1.2× slower); over HTTP the shard is read
        whole (a 64-object YCB shard is 12 MB), and the last two so read are kept, since
        `record` opens a shard per object; other filesystems read the ranges pyarrow asks for."""
        rel = self.shards[shard]["path"]
        if isinstance(self.fs, LocalFileSystem):
            with pq.ParquetFile(posixpath.join(self.root, rel)) as file:
                yield file
        elif {"http", "https"} & set(self.fs.protocol if isinstance(self.fs.protocol, tuple) else (self.fs.protocol,)):
            with pq.ParquetFile(pa.BufferReader(self._whole_shard(shard))) as file:
                yield file
        else:
            with self.fs.open(posixpath.join(self.root, rel), "rb") as f, pq.ParquetFile(f) as file:
                yield file

    def _whole_shard(self, shard: int) -> bytes:
        if shard not in self._shard_bytes:
            if len(self._shard_bytes) >= 2:
                self._shard_bytes.pop(next(iter(self._shard_bytes)))
            self._shard_bytes[shard] = self.read_bytes(self.shards[shard]["path"])
        return self._shard_bytes[shard]

    def row_groups(self) -> list[tuple[int, int]]:
        """Every (shard, row group): the pieces readers divide among workers."""
        return [(i, g) for i, s in enumerate(self.shards) for g in range(s["row_groups"])]

    def tables(self, units: Sequence[tuple[int, int]] | None = None, columns: Sequence[str] | None = None) -> Iterator[pa.Table]:
        """The row groups of the given units (all by default) as tables, in order. The next one
        is read and decoded on a background thread, its columns by pyarrow's own threads, while
        this one is consumed (pyarrow releases the GIL for most of it); that also hides a remote
        filesystem's latency."""
        units = self.row_groups() if units is None else list(units)
        if not units:
            return
        # The pool is left first (waiting for a read in flight), then the files close.
        with contextlib.ExitStack() as stack, ThreadPoolExecutor(max_workers=1) as pool:
            files: dict[int, pq.ParquetFile] = {}

            def read(unit: tuple[int, int]) -> pa.Table:
                shard, group = unit
                if shard not in files:
                    files[shard] = stack.enter_context(self.parquet(shard))
                return files[shard].read_row_group(group, columns=list(columns) if columns else None, use_threads=True)

            pending = pool.submit(read, units[0])
            for following in [*units[1:], None]:
                table = pending.result()
                if following is not None:
                    pending = pool.submit(read, following)
                yield table

    def records(self, units: Sequence[tuple[int, int]] | None = None, columns: Sequence[str] | None = None) -> Iterator[Record]:
        """Records of the given units (all by default), in order."""
        for table in self.tables(units, columns):
            yield from table_records(table)

    def __iter__(self) -> Iterator[Record]:
        return self.records()

    def record(self, object_id: str) -> Record:
        """One object's record, by id."""
        for index, shard in enumerate(self.shards):
            if object_id not in shard["objects"]:
                continue
            row = shard["objects"].index(object_id)
            with self.parquet(index) as file:
                for group in range(file.num_row_groups):
                    rows = file.metadata.row_group(group).num_rows
                    if row < rows:
                        return next(table_records(file.read_row_group(group).slice(row, 1)))
                    row -= rows
        raise KeyError(f"{object_id} is not in the shards of {self.root}")


    def split(self) -> Split:
        """The split of the build's objects into training, validation and test (`gomp_data.splits`)."""
        try:
            data = self.read_bytes(SPLIT_FILE)
        except ShardError as e:
            raise ShardError(f"{e}: a build made before builds recorded their split; run its gomp-data build command "
                             "with this version") from e
        return parse_split(data, self.url)

    def local_assets(self, object_id: str) -> Path:
        """A local folder with the object's `assets` artifacts (object.xml, mesh.obj, hulls/):
        the build's own folder when it is local; for a remote build, a copy in the download cache
        (`remote-assets/<sha256 of the assets' file table>`: the files' own hashes name it),
        fetched once, each file checked against the sha256 of the stage record."""
        folder = posixpath.join(self.root, "objects", object_id)
        if isinstance(self.fs, LocalFileSystem):
            return Path(folder) / "assets"
        try:
            files = json.loads(self.read_bytes(f"objects/{object_id}/stage-assets.json"))["files"]
            cached = default_cache_dir() / "remote-assets" / sha256_bytes(canonical_json(files).encode())
            if not cached.is_dir():
                _fetch_checked(self.fs, posixpath.join(folder, "assets"), files, cached)
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ShardError(f"{self.url}: the assets of {object_id} cannot be fetched ({e})") from e
        return cached


def _fetch_checked(fs, remote: str, files: dict[str, list], target: Path) -> None:
    """Copy every file of `files` (relative path → [size, sha256]) from `remote` into a staging
    folder beside `target`, check each hash, then rename the folder into place."""
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        for rel, (_, digest) in files.items():
            (staging / rel).parent.mkdir(parents=True, exist_ok=True)
            try:
                fs.get_file(posixpath.join(remote, rel), str(staging / rel))
            except Exception as e:  # each fsspec backend raises its own
                raise OSError(f"{rel}: {type(e).__name__}: {e}") from e
            if sha256_file(staging / rel) != digest:
                raise ValueError(f"{rel} does not match the sha256 of its stage record")
        replace_dir(staging, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def filesystem(url: str, storage_options: dict | None = None):
    """fsspec's filesystem and path for `url`; a ConfigError naming the package to install when
    the protocol needs one that is missing (http(s) ships with this package; s3fs, gcsfs are extras)."""
    try:
        return fsspec.core.url_to_fs(url, **(storage_options or {}))
    except ImportError as e:
        protocol = fsspec.core.split_protocol(url)[0]
        hint = known_implementations.get(protocol, {}).get("err", "")
        extra = {"s3": " (pip install 'gomp-data[s3]')", "gs": " (pip install 'gomp-data[gcs]')", "gcs": " (pip install 'gomp-data[gcs]')"}
        raise ConfigError(f"{url}: reading {protocol}:// needs a package that is not installed: {hint or e}"
                          f"{extra.get(protocol, '')}") from e
    except ValueError as e:
        raise ConfigError(f"{url}: {e}") from e


def open(url: str, storage_options: dict | None = None) -> GraspSets:  # noqa: A001 - the API the issue names
    """Open the graspable sets of a build folder (local path or fsspec URL)."""
    return GraspSets(url, storage_options)

