"""The shipped sampler's figures regrouped by the family split (issue 20, item 1).

    .venv/bin/python benchmarks/sampler_family_split.py [--seed 0]

Reads the per-object rows of `results-sampler-training.json` and `results-sampler-validation.json`
(`gomp-data sampler eval` of `models/se3dif-compact.pt`, 100 grasps an object; BENCHMARKS.md,
issue 4) and groups them by the YCB catalogue's families and by the side of the family split at
`--seed` (`gomp_data.splits.draw_split`, the 88 objects with a scan). A held-out family's objects
that the checkpoint trained on (it was split object by object) are counted apart: they are not
unseen shapes for it. Prints JSON: per family and per side, the means over objects of success,
coverage and the analytic annotator's collision-free success, and the validation and test
families pooled.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from gomp_data.datasets import YcbSource
from gomp_data.splits import draw_split

HERE = Path(__file__).parent
KEYS = ("success_rate", "coverage", "analytic_collision_free_success_rate")


def rows() -> dict[str, dict]:
    """Each evaluated object's row, with whether the checkpoint trained on it."""
    out = {}
    for name, trained in (("results-sampler-training.json", True), ("results-sampler-validation.json", False)):
        for row in json.loads((HERE / name).read_text())["objects"]:
            out[row["object_id"]] = row | {"trained_on": trained}
    return out


def means(group: list[dict]) -> dict:
    return {"objects": len(group)} | {k: round(float(np.mean([r[k] for r in group])), 3) if group else None for k in KEYS}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    entries = [e for e in YcbSource(None).entries() if e.available]
    family = {e.object_id: e.family or e.object_id for e in entries}
    split = draw_split(sorted(family), args.seed, families=family)
    evaluated = rows()
    report: dict = {"seed": args.seed, "sides": {}, "families": {}}
    for side in ("training", "validation", "test"):
        ids = [i for i in split.side(side) if i in evaluated]
        report["sides"][side] = {
            "all": means([evaluated[i] for i in ids]),
            "checkpoint_trained_on": means([evaluated[i] for i in ids if evaluated[i]["trained_on"]]),
            "checkpoint_held_out": means([evaluated[i] for i in ids if not evaluated[i]["trained_on"]]),
            "not_evaluated": sorted(set(split.side(side)) - set(evaluated))}
        for name in sorted({family[i] for i in ids}):
            members = [evaluated[i] for i in ids if family[i] == name]
            report["families"][name] = {"side": side, "trained_on": sum(r["trained_on"] for r in members)} | means(members)
    held_out = [evaluated[i] for side in ("validation", "test") for i in split.side(side) if i in evaluated]
    report["held_out_families"] = {"all": means(held_out), "checkpoint_trained_on": means([r for r in held_out if r["trained_on"]]),
                                   "checkpoint_held_out": means([r for r in held_out if not r["trained_on"]]),
                                   "never_seen": sorted(r["object_id"] for r in held_out if not r["trained_on"])}
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
