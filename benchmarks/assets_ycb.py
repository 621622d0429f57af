"""Benchmark of the assets stage on the YCB mirror: wall time, per-object time, fidelity, physics checks.

    .venv/bin/python benchmarks/assets_ycb.py --mirror ../shared/ycb --out /tmp/a --workers 2

Runs `gomp-data build --stages assets` on a clean OUT (and a clean cache), then the identical
command again (it must be all cache hits), then checks every built object: the MJCF compiles
with mass within 1% and principal inertia within 5% of the repaired mesh's, the USD reopens
with its physics schemas. Prints a JSON report (medians, percentiles, per-object rows).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import trimesh
from pxr import Usd, UsdPhysics


def run(cmd: list[str], env: dict) -> tuple[float, int]:
    start = time.perf_counter()
    code = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode
    return time.perf_counter() - start, code


def check_object(folder: Path, meta: dict) -> dict:
    """Physics and USD checks of one object's assets against its repaired mesh."""
    model = mujoco.MjModel.from_xml_path(str(folder / "object.xml"))
    mesh = trimesh.load(folder / "mesh.obj", force="mesh")
    expected = np.sort(np.linalg.eigvalsh(mesh.moment_inertia * meta["mass"] / mesh.volume))
    inertia_err = float(np.max(np.abs(np.sort(model.body_inertia[1]) - expected) / expected))
    stage = Usd.Stage.Open(str(folder / "object.usd"))
    root = stage.GetDefaultPrim()
    hulls = [p for p in stage.Traverse() if p.HasAPI(UsdPhysics.CollisionAPI)]
    usd_ok = (
        root.HasAPI(UsdPhysics.RigidBodyAPI)
        and root.HasAPI(UsdPhysics.MassAPI)
        and len(hulls) == meta["hull_count"]
        and all(UsdPhysics.MeshCollisionAPI(p).GetApproximationAttr().Get() == "convexHull" for p in hulls)
    )
    return {
        "mass_err": abs(float(model.body_mass[1]) - meta["mass"]) / meta["mass"],
        "inertia_err": inertia_err,
        "usd_ok": bool(usd_ok),
    }


def summary(values: list[float]) -> dict:
    a = np.asarray(values, dtype=float)
    return {"median": float(np.median(a)), "p90": float(np.percentile(a, 90)), "max": float(a.max()), "min": float(a.min())}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mirror", default="../shared/ycb")
    ap.add_argument("--out", default="/tmp/gomp-bench-assets")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", default=None)
    args = ap.parse_args()
    out = Path(args.out)
    cache = out.with_name(out.name + "-cache")
    shutil.rmtree(out, ignore_errors=True)
    shutil.rmtree(cache, ignore_errors=True)
    env = os.environ | {"GOMP_DATA_CACHE": str(cache)}
    exe = str(Path(sys.executable).with_name("gomp-data"))
    cmd = [exe, "build", "--objects", "ycb", "--ycb-mirror", args.mirror, "--out", str(out), "--stages", "assets",
           "--workers", str(args.workers)] + (["--only", args.only] if args.only else [])
    wall, code = run(cmd, env)
    rerun_wall, rerun_code = run(cmd, env)

    rows, failures = [], []
    for record_path in sorted(out.glob("objects/*/stage-assets.json")):
        record = json.loads(record_path.read_text())
        if record["outcome"] != "ok":
            failures.append({"object": record["object_id"], "error": record["error"]})
            continue
        folder = record_path.parent / "assets"
        meta = json.loads((folder / "meta.json").read_text())
        t = record["summary"]["timings"]
        rows.append(
            {
                "object": record["object_id"],
                "seconds": record["seconds"],
                "repair_s": t["repair"],
                "decompose_s": t["decompose"],
                "write_s": t["write"],
                "hulls": meta["hull_count"],
                "max_hull_vertices": meta["hull_max_vertices"],
                "volume_ratio": meta["fidelity"]["volume_ratio"],
                "surface_p95_mm": 1000 * meta["fidelity"]["surface_p95"],
                "meets_target": meta["fidelity"]["meets_target"],
                "threshold": meta["decomposition"]["threshold"],
                "trimmed": meta["decomposition"]["trimmed"],
                "trim_s": sum(
                    s for a, s in zip(meta["decomposition"]["attempts"], t["decompose_attempts"]) if a["trimmed"]
                ),
            }
            | check_object(folder, meta)
        )
    report = {
        "command": " ".join(cmd),
        "exit_code": code,
        "wall_s": wall,
        "rerun_wall_s": rerun_wall,
        "rerun_exit_code": rerun_code,
        "objects_built": len(rows),
        "failures": failures,
        "seconds": summary([r["seconds"] for r in rows]),
        "decompose_s": summary([r["decompose_s"] for r in rows]),
        "volume_ratio": summary([r["volume_ratio"] for r in rows]),
        "surface_p95_mm": summary([r["surface_p95_mm"] for r in rows]),
        "hulls": summary([r["hulls"] for r in rows]),
        "meets_target": sum(r["meets_target"] for r in rows),
        "trimmed": [r["object"] for r in rows if r["trimmed"]],
        "missing_target": [r["object"] for r in rows if not r["meets_target"]],
        "mass_err_max": max(r["mass_err"] for r in rows),
        "inertia_err_max": max(r["inertia_err"] for r in rows),
        "usd_ok": sum(r["usd_ok"] for r in rows),
        "rows": rows,
    }
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
