"""Benchmark of reading a build's shards: the numpy reader and the torch IterableDataset.

    .venv/bin/python benchmarks/shards_read.py /tmp/e --epochs 20

For each reader (plain `GraspSets` iteration in one process; `GraspSetStream` of single records
and of batches through a DataLoader with 0 and 2 persistent workers) it streams whole records for
`--epochs` epochs after one warm-up epoch and reports the median records per second over the
epochs, and checks that every record was seen exactly once in every epoch.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
from torch.utils.data import DataLoader

from gomp_data.shards import open as open_sets
from gomp_data.shards.stream import GraspSetStream


POLICY_COLUMNS = ["object_id", "object_xml", "mass", "keypoints", "observation_points", "ref_T_world_obj"]
"""What a manipulation-policy trainer reads (no grasps): a projection, timed separately."""


def decode_ceiling(sets, epochs: int) -> dict:
    """pyarrow's own decoding of every row group (both cores, no conversion): what any reader of
    these Parquet files can at most reach here."""
    rates = []
    with contextlib.ExitStack() as stack:
        files = [stack.enter_context(sets.parquet(i)) for i in range(len(sets.shards))]
        for _ in range(epochs + 1):
            start = time.perf_counter()
            rows = sum(files[s].read_row_group(g, use_threads=True).num_rows for s, g in sets.row_groups())
            rates.append(rows / (time.perf_counter() - start))
    return {"median_records_per_s": float(np.median(rates[1:]))}


def epochs_of(make_iter, epochs: int, expected: Counter) -> dict:
    """Records per second of each epoch (the first is a warm-up), and whether each was exact."""
    rates, exact = [], True
    for epoch in range(epochs + 1):
        seen: Counter = Counter()
        start = time.perf_counter()
        for item in make_iter(epoch):
            ids = item["object_id"]
            seen.update([ids] if isinstance(ids, str) else ids)
        seconds = time.perf_counter() - start
        exact &= seen == expected
        if epoch:
            rates.append(sum(seen.values()) / seconds)
    return {"median_records_per_s": float(np.median(rates)), "min": float(np.min(rates)), "max": float(np.max(rates)),
            "every_record_once_per_epoch": bool(exact)}


def repeated(out: Path, times: int, folder: Path) -> Path:
    """A build folder whose manifest lists every shard of `out` `times` over (the shard folder is
    a link): one long epoch, so that worker start-up does not dominate a 67-record epoch."""
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["shards"] = manifest["shards"] * times
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "manifest.json").write_text(json.dumps(manifest))
    link = folder / "graspsets"
    if not link.exists():
        link.symlink_to((out / "graspsets").resolve())
    return folder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path)
    parser.add_argument("--epochs", type=int, default=20)
    parser.add_argument("--shuffle-buffer", type=int, default=32)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--repeat", type=int, default=1, help="List every shard this many times (see repeated()).")
    parser.add_argument("--report", type=Path, default=Path(__file__).with_name("results-shards-read.json"))
    args = parser.parse_args()

    if args.repeat > 1:
        args.out = repeated(args.out, args.repeat, Path(tempfile.mkdtemp(prefix="shards-read-")))
    sets = open_sets(str(args.out))
    expected = Counter(sets.object_ids)
    report = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "repeat": args.repeat, "records": len(sets),
              "shards": len(sets.shards), "row_groups": len(sets.row_groups()),
              "mean_record_bytes": sum(s["bytes"] for s in sets.shards) / len(sets), "readers": {}}
    report["readers"]["pyarrow read_row_group only (2 threads)"] = decode_ceiling(sets, args.epochs)
    report["readers"]["GraspSets (numpy, 1 process)"] = epochs_of(lambda e: iter(sets), args.epochs, expected)
    runs = [(0, None, None), (2, None, None), (0, args.batch_size, None), (2, args.batch_size, None), (0, "row_group", None),
            (2, "row_group", None),
            (2, args.batch_size, POLICY_COLUMNS)]
    for workers, batch, columns in runs:
        stream = GraspSetStream(str(args.out), shuffle_buffer=args.shuffle_buffer, seed=0, batch_size=batch, columns=columns)
        loader = DataLoader(stream, batch_size=None, num_workers=workers, persistent_workers=workers > 0)

        def run(epoch: int, stream=stream, loader=loader):
            stream.set_epoch(epoch)
            return iter(loader)

        name = f"GraspSetStream(batch_size={batch}{', policy columns' if columns else ''}), DataLoader num_workers={workers}"
        report["readers"][name] = epochs_of(run, args.epochs, expected)
    print(json.dumps(report, indent=2))
    args.report.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
