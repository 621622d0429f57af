"""Per-object comparison of two builds of the same objects: hulls, fidelity, grasps, references.

    .venv/bin/python benchmarks/compare_builds.py OLD_OUT NEW_OUT

Made to see what a change to the assets does downstream (BENCHMARKS.md, issue 2: trimmed hulls):
both OUTs are built with `--stages references` from the same mirror and seed, by two commits.
Prints a markdown table of the objects that both builds took through the references stage.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def object_row(folder: Path) -> dict | None:
    """What the stage records and meta.json say of one object; None before its references stage ran."""
    records = {s: folder / f"stage-{s}.json" for s in ("grasps", "references")}
    if not all(p.exists() for p in records.values()):
        return None
    grasps, references = (json.loads(p.read_text()) for p in records.values())
    meta = json.loads((folder / "assets" / "meta.json").read_text())
    summary = grasps.get("summary") or {}
    return {
        "hulls": meta["hull_count"],
        "volume_ratio": meta["fidelity"]["volume_ratio"],
        "collision_free": summary.get("collision_free", 0),
        "successes": summary.get("successes", 0),
        "success_rate": summary.get("success_rate_collision_free", 0.0),
        "references": (references.get("summary") or {}).get("kept", 0) if references["outcome"] == "ok" else 0,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    args = ap.parse_args()
    columns = ["hulls", "volume_ratio", "collision_free", "successes", "success_rate", "references"]
    print("| object | " + " | ".join(f"{c.replace('_', ' ')} old → new" for c in columns) + " |")
    print("|---" * (len(columns) + 1) + "|")
    for folder in sorted((args.new / "objects").iterdir()):
        old, new = object_row(args.old / "objects" / folder.name), object_row(folder)
        if old is None or new is None:
            continue
        cells = [f"{old[c]:.2f} → {new[c]:.2f}" if isinstance(new[c], float) else f"{old[c]} → {new[c]}" for c in columns]
        print(f"| {folder.name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
