"""Sampler checkpoints side by side on held-out families, from `gomp-data sampler eval` reports (issue 20).

    .venv/bin/python benchmarks/sampler_held_out.py --split /tmp/mix-analytic/split.json \
        --report new=/tmp/s20/eval-new-energy-ycb.json --report shipped=/tmp/s20/eval-shipped-energy-ycb.json ... [--json FILE]

Each `--report NAME=FILE` is one eval run (the same objects, 100 grasps an object). Objects where
the analytic annotator found fewer than `--min-successes` successful grasps (20, as `sampler
train` and issue 4's evaluation require) have no set to cover and are left out of every mean,
named in the output. Prints JSON: per report, the means over objects of success, collision-free
rate, coverage and the analytic collision-free success, with the sampling rate of those objects
(grasps over sampling seconds); per side of the split, per family, and overall; and the whole
run's sampling rate, the objects left out included (`grasps_per_second` at the top of a report).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

KEYS = ("success_rate", "collision_free_rate", "coverage", "analytic_collision_free_success_rate")


def analytic_successes(row: dict) -> int:
    rate = row["analytic_success_rate"]
    return int(round(rate * row["analytic_candidates"])) if np.isfinite(rate) else 0  # NaN: no candidate at all


def means(rows: list[dict]) -> dict:
    if not rows:
        return {"objects": 0}
    rate = sum(r["samples"] for r in rows) / sum(r["sampling_seconds"] for r in rows)
    return {"objects": len(rows), **{k: round(float(np.nanmean([r[k] for r in rows])), 3) for k in KEYS},
            "grasps_per_second": round(rate, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", type=Path, required=True, help="The build's split.json (its families).")
    parser.add_argument("--report", action="append", required=True, help="NAME=FILE of a sampler eval --json")
    parser.add_argument("--min-successes", type=int, default=20)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    split = json.loads(args.split.read_text())
    side = {i: s for s in ("training", "validation", "test") for i in split[s]}
    families_of = split.get("families", {})  # older split files have none
    out: dict = {"min_analytic_successes": args.min_successes, "reports": {}}
    for item in args.report:
        name, path = item.split("=", 1)
        report = json.loads(Path(path).read_text())
        kept = [r for r in report["objects"] if analytic_successes(r) >= args.min_successes]
        families = sorted({families_of.get(r["object_id"], r["object_id"]) for r in kept})
        out["reports"][name] = {
            "file": path, "checkpoint": report["checkpoint"], "discriminator": report.get("discriminator"),
            "grasps_per_second": round(report["grasps_per_second"], 1),  # the whole run's, left-out objects included
            "left_out": sorted(r["object_id"] for r in report["objects"] if r not in kept),
            "overall": means(kept),
            "sides": {s: means([r for r in kept if side.get(r["object_id"]) == s]) for s in ("validation", "test")
                      if any(side.get(r["object_id"]) == s for r in kept)},
            "families": {f: means([r for r in kept if families_of.get(r["object_id"], r["object_id"]) == f]) for f in families},
        }
    text = json.dumps(out, indent=2)
    if args.json:
        args.json.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
