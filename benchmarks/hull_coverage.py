"""How much of each object's mesh volume its collision hulls cover, for a built OUT.

    .venv/bin/python benchmarks/hull_coverage.py OUT

The fidelity target bounds the union's volume and its distance to the mesh surface, but not the
part of the mesh that no hull holds, which trimmed hulls (gomp_data/assets/trim.py) give up.
This measures it exactly with manifold3d: volume(union of hulls ∩ mesh) / volume(mesh).
Prints a JSON report: per object, and the distribution for plain and for trimmed hulls.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import trimesh

from gomp_data.assets.fidelity import union_solid
from gomp_data.assets.repair import trimesh_to_manifold


def coverage(folder: Path, meta: dict) -> float:
    mesh = trimesh_to_manifold(trimesh.load(folder / "mesh.obj", force="mesh", process=False))
    union = union_solid([trimesh.load(folder / f, force="mesh", process=False).vertices for f in meta["hull_files"]])
    return float((union ^ mesh).volume() / mesh.volume())


def summary(values: list[float]) -> dict:
    a = np.asarray(values)
    return {"count": len(a), "min": float(a.min()), "median": float(np.median(a)), "max": float(a.max())} if len(a) else {}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out", type=Path)
    args = ap.parse_args()
    rows = []
    for folder in sorted(args.out.glob("objects/*/assets")):
        meta = json.loads((folder / "meta.json").read_text())
        rows.append({"object": meta["object_id"], "trimmed": meta["decomposition"]["trimmed"], "coverage": coverage(folder, meta)})
    report = {
        "plain": summary([r["coverage"] for r in rows if not r["trimmed"]]),
        "trimmed": summary([r["coverage"] for r in rows if r["trimmed"]]),
        "rows": rows,
    }
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
