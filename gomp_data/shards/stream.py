"""A torch `IterableDataset` over a build's shards, for DataLoader workers and distributed ranks.

The unit of work is a Parquet row group. Every epoch the units are permuted with a seed shared
by all ranks, then dealt out round-robin to the (rank, worker) slots, so each record is read by
exactly one slot per epoch. Within a slot a seeded shuffle buffer mixes records across units.
Call `set_epoch(e)` before each epoch (as with `DistributedSampler`) to get a new order; with
`persistent_workers=True` the workers keep their copy of the dataset, so each also counts its
own epochs (the same order as `set_epoch(0), set_epoch(1), …`). Ranks get whole row groups,
so their record counts can differ by up to one row group per slot: under DDP, wrap the loop in
`torch.distributed.algorithms.Join` (or cap each rank's steps) rather than assume equal counts.

Ask the stream for batches (`batch_size=B`, DataLoader `batch_size=None`): a DataLoader worker
hands the main process one shared-memory segment per item it yields, and a batch amortises it
over B records. On 2 cores, full records stream fastest with no workers (about 6,000 records/s
in row-group batches and 3,500–4,300 in batches of 16, against 3,100–3,700 and 2,300–3,200
with 2 workers: creating and mapping each batch's segment costs more than a second decoding
process gains, and pyarrow already decodes on both cores); with more cores, or fewer columns,
workers pay (benchmarks/shards_read.py, BENCHMARKS.md).
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Iterator, Sequence

import numpy as np
import pyarrow as pa
import torch
from torch.utils.data import IterableDataset, get_worker_info

from gomp_data.shards.reader import GraspSets, Record, binary_values, item_shape, one_array
from gomp_data.shards.schema import SCHEMA, dtype, shape


def _rank_and_world() -> tuple[int, int]:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))


def to_tensors(record: Record) -> dict:
    """numpy arrays become tensors, copied into one buffer (see `_packed`; Arrow's buffers are
    read-only, torch tensors are writable); strings and lists of strings stay as they are."""
    numeric = {k: (True, [v]) for k, v in record.items() if isinstance(v, (np.ndarray, np.generic))}
    return record | {k: v[0] for k, v in _packed(numeric).items()}


ROW_GROUP = "row_group"
"""`batch_size` for batches that are whole row groups (see `GraspSetStream`)."""
FIELDS = {f.name: (f, dtype(f), item_shape(f), shape(f)) for f in SCHEMA}
"""Each column's field, bytes dtype, row shape and schema shape, parsed from the metadata once."""
GROUPS = {name: dims[0] for name, (_, _, _, dims) in FIELDS.items() if dims and isinstance(dims[0], str)}
"""Per-item columns and the count ("grasps" or "references") their length is."""


def collate(records: Sequence[Record]) -> dict:
    """A batch: fixed-size arrays stacked (B, ...); per-grasp and per-reference arrays
    concatenated along the first axis, with `grasps_count` / `references_count` (B,) to split
    them (`torch.split(batch["grasp_score"], batch["grasps_count"].tolist())`); strings (and
    the hull lists) as numpy object arrays (see `_objects`)."""
    batch, pieces = {}, {}
    for name in records[0]:
        values = [r[name] for r in records]
        group = GROUPS.get(name)
        if group:
            pieces.setdefault(f"{group}_count", (False, [np.array([len(v) for v in values], dtype=np.int64)]))
            pieces[name] = (False, values)
        elif isinstance(values[0], (np.ndarray, np.generic)):
            pieces[name] = (True, values)
        else:
            batch[name] = _objects(values)
    return batch | _packed(pieces)


def collate_table(table: pa.Table) -> dict:
    """A whole row group as one batch, laid out as `collate` lays out its records, with one copy
    per column and no per-record arrays: a bytes column's rows are already contiguous."""
    n, batch, pieces = table.num_rows, {}, {}
    for name in table.column_names:
        (field, kind, dims, fixed), column = FIELDS[name], one_array(table.column(name))
        if kind is not None:
            values, ends = binary_values(column, kind)
            if name in GROUPS:
                size = math.prod(dims[1:])
                pieces.setdefault(f"{GROUPS[name]}_count", (False, [(np.diff(ends) // size).astype(np.int64)]))
                pieces[name] = (False, [values.reshape(-1, *dims[1:])])
            else:
                pieces[name] = (False, [values.reshape(n, *dims)])
        elif pa.types.is_fixed_size_list(field.type):
            pieces[name] = (False, [column.flatten().to_numpy().reshape(n, *fixed)])
        elif pa.types.is_floating(field.type):
            pieces[name] = (False, [column.to_numpy()])
        else:
            batch[name] = _objects(column.to_pylist())
    return batch | _packed(pieces)


def _objects(values: list) -> np.ndarray:
    """A batch's strings (or lists of strings) as a numpy object array, which DataLoader passes
    on as it is: a list it walks element by element, and on the YCB row-group batches that walk
    over the hull paths was 45% of the stream's time."""
    out = np.empty(len(values), dtype=object)
    for i, value in enumerate(values):
        out[i] = value
    return out


def _packed(pieces: dict[str, tuple[bool, list]]) -> dict[str, torch.Tensor]:
    """Stack (True) or concatenate (False) each field's arrays into its slice of one uint8 tensor.

    With every tensor a view of one buffer, a DataLoader worker shares one memory segment per
    item instead of one per tensor (~30): with 2 workers on the YCB shards, single records went
    from 58 to 410 records/s and batches of 16 from 1,100 to 1,500 (benchmarks/shards_read.py).
    In a worker the buffer is made in shared memory at once, which saves copying it there when
    it is sent."""
    layout, offset = {}, 0
    for name, (stack, values) in pieces.items():
        first = values[0]
        dims = (len(values), *first.shape) if stack else (sum(len(v) for v in values), *first.shape[1:])
        layout[name] = (offset, first.dtype, dims)
        offset += -(-math.prod(dims) * first.dtype.itemsize // 8) * 8
    buffer = torch.empty(offset, dtype=torch.uint8)
    if get_worker_info() is not None:
        buffer.share_memory_()
    raw, batch = buffer.numpy(), {}
    for name, (start, dtype, dims) in layout.items():
        size = math.prod(dims) * dtype.itemsize
        out = raw[start:start + size].view(dtype).reshape(dims)
        stack, values = pieces[name]
        (np.stack if stack else np.concatenate)(values, out=out)
        batch[name] = buffer[start:start + size].view(torch.from_numpy(out[:0]).dtype).view(dims)
    return batch


class GraspSetStream(IterableDataset):
    """Object records of a build (local path or fsspec URL) as dicts of tensors.

    shuffle_buffer: records held for shuffling (0: units in order, records in order).
    batch_size: yield `collate`d batches of this many records (the last may be smaller) instead
      of single records (with DataLoader, pass DataLoader `batch_size=None`). `"row_group"`:
      each batch is one whole row group (32 records), made with one copy per column and 1.4–1.7×
      faster; the same records then always share a batch, and `shuffle_buffer` > 0 only permutes
      the row groups every epoch.
    columns: read only these columns (all by default).
    """

    def __init__(self, url: str, shuffle_buffer: int = 0, seed: int = 0, batch_size: int | str | None = None,
                 columns: Sequence[str] | None = None, storage_options: dict | None = None) -> None:
        super().__init__()
        self.url, self.storage_options = str(url), storage_options
        self.shuffle_buffer, self.seed, self.batch_size, self.columns = shuffle_buffer, seed, batch_size, columns
        self.epoch = 0
        self._worker_epochs = 0
        """Epochs this copy has run inside a DataLoader worker (persistent workers keep it)."""
        self._sets: GraspSets | None = None

    @property
    def sets(self) -> GraspSets:
        """Opened lazily, so each DataLoader worker opens its own filesystem handle."""
        if self._sets is None:
            self._sets = GraspSets(self.url, self.storage_options)
        return self._sets

    def __getstate__(self) -> dict:
        return self.__dict__ | {"_sets": None}

    def __len__(self) -> int:
        """Records (not batches) in one epoch, over all ranks and workers together."""
        return len(self.sets)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def slot_units(self, slot: int, slots: int, epoch: int) -> list[tuple[int, int]]:
        """The row groups one of `slots` (rank × worker) readers takes in `epoch`."""
        units = self.sets.row_groups()
        if self.shuffle_buffer:
            order = np.random.default_rng([self.seed, epoch]).permutation(len(units))
            units = [units[i] for i in order]
        return units[slot::slots]

    def __iter__(self) -> Iterator[dict]:
        rank, world = _rank_and_world()
        info = get_worker_info()
        worker, workers = (info.id, info.num_workers) if info else (0, 1)
        slot = rank * workers + worker
        epoch = self.epoch + self._worker_epochs
        if info is not None:
            self._worker_epochs += 1
        units = self.slot_units(slot, world * workers, epoch)
        if info is not None:  # a record or batch is one buffer: share it by name, not one descriptor per tensor
            torch.multiprocessing.set_sharing_strategy("file_system")
        if self.batch_size == ROW_GROUP:
            yield from map(collate_table, self.sets.tables(units, self.columns))
            return
        records = self.sets.records(units, self.columns)
        if self.shuffle_buffer:
            records = _shuffled(records, self.shuffle_buffer, np.random.default_rng([self.seed, epoch, slot]))
        if self.batch_size is None:
            yield from map(to_tensors, records)
            return
        while chunk := list(itertools.islice(records, self.batch_size)):
            yield collate(chunk)


def _shuffled(records: Iterator[Record], size: int, rng: np.random.Generator) -> Iterator[Record]:
    """Reservoir-style shuffle buffer: hold `size` records, emit a random one as each arrives."""
    buffer: list[Record] = []
    for record in records:
        if len(buffer) < size:
            buffer.append(record)
            continue
        i = int(rng.integers(size))
        yield buffer[i]
        buffer[i] = record
    rng.shuffle(buffer)
    yield from buffer
