"""Per-object comparison of two builds of the same objects: hulls, grasps, references, rejections.

    .venv/bin/python benchmarks/compare_builds.py A B [--names sampler,analytic] [--only ID,ID] [--json FILE]

Made to see what a change does downstream: two commits' assets (BENCHMARKS.md, issue 2), or two
grasp sources on the same objects (issue 17: the SE(3)-diffusion sampler against the analytic
annotator). Reads the stage records of the objects both builds took to the grasps stage and
prints a markdown table (A → B in each cell), every rejection or failure with its stage and
reason, and the totals: objects with references and references kept.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def object_row(folder: Path) -> dict | None:
    """What the stage records and meta.json say of one object; None before its grasps stage ran."""
    records = {s: folder / f"stage-{s}.json" for s in ("grasps", "references")}
    if not records["grasps"].exists():
        return None
    grasps = json.loads(records["grasps"].read_text())
    references = json.loads(records["references"].read_text()) if records["references"].exists() else {"outcome": "not run"}
    meta = json.loads((folder / "assets" / "meta.json").read_text())
    summary = grasps.get("summary") or {}
    stopped = next((r for r in (grasps, references) if r["outcome"] in ("failed", "rejected")), None)
    return {
        "hulls": meta["hull_count"],
        "candidates": summary.get("candidates", 0),
        "collision_free": summary.get("collision_free", 0),
        "successes": summary.get("successes", 0),
        "success_rate": summary.get("success_rate_collision_free", 0.0),
        "references": (references.get("summary") or {}).get("kept", 0) if references["outcome"] == "ok" else 0,
        "reason": f"{stopped['stage']}: {stopped['error']['message']}" if stopped else "",
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--names", default="A,B")
    ap.add_argument("--only", help="comma-separated object ids")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    names = args.names.split(",")
    only = set(args.only.split(",")) if args.only else None
    rows = {}
    for folder in sorted((args.b / "objects").iterdir()):
        if only and folder.name not in only:
            continue
        a, b = object_row(args.a / "objects" / folder.name), object_row(folder)
        if a is not None and b is not None:
            rows[folder.name] = {names[0]: a, names[1]: b}
    columns = ["collision_free", "successes", "success_rate", "references"]
    print("| object | " + " | ".join(f"{c.replace('_', ' ')} {names[0]} → {names[1]}" for c in columns) + " |")
    print("|---" * (len(columns) + 1) + "|")
    for object_id, pair in rows.items():
        a, b = pair.values()
        cells = [f"{a[c]:.2f} → {b[c]:.2f}" if isinstance(b[c], float) else f"{a[c]} → {b[c]}" for c in columns]
        print(f"| {object_id} | " + " | ".join(cells) + " |")
    print()
    for name in names:
        side = {i: pair[name] for i, pair in rows.items()}
        with_refs = [i for i, r in side.items() if r["references"]]
        print(f"{name}: {len(with_refs)} of {len(side)} objects with references, {sum(r['references'] for r in side.values())} "
              f"references kept; mean collision-free success {sum(r['success_rate'] for r in side.values()) / max(len(side), 1):.3f}")
        for object_id, r in side.items():
            if r["reason"]:
                print(f"  {object_id}: {r['reason']}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
