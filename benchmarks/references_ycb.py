"""Benchmark of the grasps and references stages on the YCB mirror.

    .venv/bin/python benchmarks/references_ycb.py --mirror ../shared/ycb --out /tmp/bench-a --workers 2

Runs `gomp-data build --stages references` (assets are reused when the same OUT already has
them), then: per object the candidates and the fraction passing the table check, settling and
the re-grasp trial, references kept; an independent re-simulation of every kept reference (a
fresh MuJoCo model from object.xml dropped on a plane, no nudge) for "at rest within
thresholds"; and the settling rate (simulations of 2 s per second) over all objects.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from gomp_data.poses import from_qpos, rotation_angle, to_qpos
from gomp_data.sim import Settler, rest_on_table
from gomp_data.success import SUCCESS


def resimulate(xml: Path, refs: list[dict], friction: float) -> list[bool]:
    """Drop each reference from 3 mm on a new plane for 2 s: still within 5 cm / 15° and at rest?"""
    spec = mujoco.MjSpec.from_file(str(xml))
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], friction=[friction, 0.005, 0.0001])
    model = spec.compile()
    data = mujoco.MjData(model)
    ok = []
    for r in refs:
        T = np.array(r["T_world_obj"])
        mujoco.mj_resetData(model, data)
        data.qpos[:7] = to_qpos(T[None])[0] + [0, 0, 0.003, 0, 0, 0, 0]
        for _ in range(int(2.0 / model.opt.timestep)):
            mujoco.mj_step(model, data)
        rested = from_qpos(data.qpos[None, :7])[0]
        near = (np.linalg.norm(rested[:3, 3] - T[:3, 3]) < SUCCESS.position
                and rotation_angle(T[:3, :3], rested[:3, :3]) < SUCCESS.angle)
        ok.append(bool(near and SUCCESS.at_rest(np.linalg.norm(data.qvel[:3]), np.linalg.norm(data.qvel[3:6]))))
    return ok


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mirror", default="../shared/ycb")
    ap.add_argument("--out", default="/tmp/bench-a")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    out = Path(args.out)
    env = os.environ | {"GOMP_DATA_CACHE": str(out.with_name(out.name + "-cache"))}
    cmd = [str(Path(sys.executable).with_name("gomp-data")), "build", "--objects", "ycb", "--ycb-mirror", args.mirror,
           "--out", str(out), "--stages", "references", "--workers", str(args.workers)]
    start = time.perf_counter()
    code = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode
    wall = time.perf_counter() - start

    rows, failures, resim = [], [], []
    for obj in sorted(out.glob("objects/*")):
        records = {s: json.loads((obj / f"stage-{s}.json").read_text()) for s in ("grasps", "references") if (obj / f"stage-{s}.json").exists()}
        if any(r["outcome"] != "ok" for r in records.values()) or len(records) < 2:
            failed = next((r for r in records.values() if r["outcome"] != "ok"), None)
            failures.append({"object": obj.name, "error": failed["error"] if failed else "not run"})
            continue
        refs = json.loads((obj / "references" / "references.json").read_text())
        s = refs["summary"]
        ok = resimulate(obj / "assets" / "object.xml", refs["references"], refs["table_friction"])
        resim += ok
        rows.append({"object": obj.name, "grasps_s": records["grasps"]["seconds"], "references_s": records["references"]["seconds"],
                     "grasp_successes": records["grasps"]["summary"]["successes"], **s, "resim_ok": sum(ok)})
    # settling rate: 200 random resting poses per object, all objects
    sims, seconds = 0, 0.0
    for obj in sorted(out.glob("objects/*/assets")):
        mesh = trimesh.load(obj / "mesh.obj", force="mesh")
        T = np.tile(np.eye(4), (200, 1, 1))
        T[:, :3, :3] = Rotation.random(200, random_state=0).as_matrix()
        settler = Settler(obj / "object.xml")
        t = time.perf_counter()
        settler.settle(rest_on_table(T, mesh.vertices))
        seconds += time.perf_counter() - t
        sims += 200
    kept = np.array([r["kept"] for r in rows])
    report = {
        "command": " ".join(cmd), "exit_code": code, "wall_s": wall,
        "objects_with_references": len(rows), "failures": failures,
        "candidates": int(sum(r["candidates"] for r in rows)),
        "table_ok": int(sum(r["table_ok"] for r in rows)), "settled": int(sum(r["settled"] for r in rows)),
        "regrasp_ok": int(sum(r["regrasp_ok"] for r in rows)),
        "kept_distribution": {str(k): int((kept == k).sum()) for k in range(0, 11)},
        "fewer_than_10": [r["object"] for r in rows if r["kept"] < 10],
        "resimulated": len(resim), "resimulated_ok": int(sum(resim)),
        "settling_sims_per_s": sims / seconds,
        "references_stage_s_median": float(np.median([r["references_s"] for r in rows])),
        "grasps_stage_s_median": float(np.median([r["grasps_s"] for r in rows])),
        "rows": rows,
    }
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
