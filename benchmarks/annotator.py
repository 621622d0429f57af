"""Benchmark of the grasp annotator on YCB objects built by the assets stage.

    .venv/bin/gomp-data build --objects ycb --ycb-mirror ../shared/ycb --out /tmp/bench-a --stages assets
    .venv/bin/python benchmarks/annotator.py --assets /tmp/bench-a --candidates 2000

Per object: antipodal candidates (collision-free at full opening), MuJoCo trials, successes, and
the time of each part; then the collision-check rate on random poses near the object and the
trial rate, for the object with the hull count closest to 16. Prints a JSON report.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from gomp_data.grasps.antipodal import sample_antipodal
from gomp_data.sim import GraspTrial
from gomp_data.gripper import TCP_Z, GripperCollider

OBJECTS = ("003_cracker_box", "005_tomato_soup_can", "006_mustard_bottle", "011_banana", "019_pitcher_base",
           "025_mug", "035_power_drill", "037_scissors", "048_hammer", "055_baseball")


def load(folder: Path):
    meta = json.loads((folder / "meta.json").read_text())
    mesh = trimesh.load(folder / "mesh.obj", force="mesh")
    hulls = [trimesh.load(folder / f, force="mesh") for f in meta["hull_files"]]
    return meta, mesh, hulls


def random_poses(n: int, seed: int) -> np.ndarray:
    """Gripper poses with the TCP within 3 cm of the object's centre, any orientation."""
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    T[:, :3, 3] = rng.normal(scale=0.03, size=(n, 3)) - TCP_Z * T[:, :3, 2]
    return T


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--assets", default="/tmp/bench-a")
    ap.add_argument("--candidates", type=int, default=2000)
    ap.add_argument("--only", default=",".join(OBJECTS))
    args = ap.parse_args()
    rows = []
    for object_id in args.only.split(","):
        folder = Path(args.assets) / "objects" / object_id / "assets"
        meta, mesh, hulls = load(folder)
        start = time.perf_counter()
        collider = GripperCollider(hulls)
        drawn = sample_antipodal(mesh, collider, args.candidates, np.random.default_rng(0))
        cand = drawn.collision_free()
        sampled_s = time.perf_counter() - start
        start = time.perf_counter()
        trial = GraspTrial(folder / "object.xml")
        result = trial.run(cand.T_obj_grasp)
        trial_s = time.perf_counter() - start
        recheck = collider.in_collision(cand.T_obj_grasp[result.success])
        rows.append({
            "object": object_id, "hulls": meta["hull_count"], "mass": meta["mass"],
            "candidates": len(cand.width), "antipodal_pairs": len(drawn.width), "surface_points_drawn": cand.sampled,
            "successes": int(result.success.sum()), "success_rate": float(result.success.mean()) if len(cand.width) else 0.0,
            "successful_in_collision": int(recheck.sum()),
            "sampling_s": sampled_s, "trials_s": trial_s, "object_s": sampled_s + trial_s,
            "trials_per_s": len(cand.width) / trial_s if len(cand.width) else 0.0,
        })
        print(json.dumps(rows[-1]), flush=True)
    ref = min(rows, key=lambda r: abs(r["hulls"] - 16))
    meta, mesh, hulls = load(Path(args.assets) / "objects" / ref["object"] / "assets")
    collider = GripperCollider(hulls)
    rates = {}
    drawn = sample_antipodal(mesh, collider, 20000, np.random.default_rng(2))
    for name, poses in (("random_poses", random_poses(20000, 1)), ("antipodal_candidates", drawn.T_obj_grasp[:20000])):
        start = time.perf_counter()
        hits = collider.in_collision(poses)
        rates[name] = {"checks_per_s": len(poses) / (time.perf_counter() - start), "colliding": float(hits.mean()), "n": len(poses)}
    trial = GraspTrial(Path(args.assets) / "objects" / ref["object"] / "assets" / "object.xml")
    report = {
        "rows": rows,
        "rate_object": ref["object"], "rate_object_hulls": ref["hulls"],
        "collision_checks": rates,
        "trials_per_s": ref["trials_per_s"],
        "simulated_seconds_per_trial": trial.params.duration, "steps_per_trial": trial.steps,
        "timestep": trial.params.timestep,
    }
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
