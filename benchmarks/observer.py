"""The student's batched partial clouds (`gomp.envs.observer`) against the ray cast (issue 19).

    .venv/bin/python benchmarks/observer.py --graspsets OUT [--envs 64] [--json benchmarks/results-observer.json]

For the build's objects at their references (N environments, object i mod n): the time of one
call for all N (median of 20) for several sample and candidate counts, and of computing one
object's visibility table, beside `partial_cloud`'s ray cast of one object (median over the
poses, then × N); and, for the default, the agreement of the seen surface with the ray cast's
noise-free hits: per observed sample the distance to the nearest hit (precision: nothing from
the hidden side) and per hit the distance to the nearest observed sample (coverage), medians
and 95th percentiles per object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree

from gomp.envs.observations import CAMERAS, WORKSPACE, partial_cloud, visible_points
from gomp.envs.observer import CANDIDATES, SAMPLES, PartialClouds, surface_sample
from gomp_data import shards

CONFIGURATIONS = ((SAMPLES, CANDIDATES), (8192, CANDIDATES), (SAMPLES, 1536), (SAMPLES, 3072))
"""(surface samples per object, candidates per camera and step)."""


def median_ms(fn, repeats: int = 20) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graspsets", required=True)
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results-observer.json"))
    args = parser.parse_args()
    sets = shards.open(args.graspsets)
    meshes, poses = {}, {}
    for object_id in sets.object_ids:
        record = sets.record(object_id)
        meshes[object_id] = trimesh.load(str(sets.local_assets(object_id) / "mesh.obj"), force="mesh")
        poses[object_id] = np.asarray(record["ref_T_world_obj"], dtype=np.float64)
    ids = [sets.object_ids[i % len(sets.object_ids)] for i in range(args.envs)]
    T = np.stack([poses[o][k % len(poses[o])] for k, o in enumerate(ids)])

    timing = []
    for samples, candidates in CONFIGURATIONS:
        surfaces = {o: surface_sample(m, samples) for o, m in meshes.items()}
        observer = PartialClouds(args.envs, candidates=candidates)
        start = time.perf_counter()
        for object_id in surfaces:
            observer.set_objects(*surfaces[object_id], [i for i, o in enumerate(ids) if o == object_id])
        tables_s = (time.perf_counter() - start) / len(surfaces)
        timing.append({"samples": samples, "candidates": candidates, "ms_for_all": round(median_ms(lambda: observer(T)), 2),
                       "table_s_per_object": round(tables_s, 3)})
        print(timing[-1])
    rng = np.random.default_rng(0)
    ray_ms = statistics.median(median_ms(lambda: partial_cloud(meshes[o], p, rng), 3) for o in meshes for p in poses[o][:3])

    agreement = {}
    for object_id, mesh in meshes.items():
        points, normals = surface_sample(mesh)
        every = PartialClouds(len(poses[object_id]), depth_noise=0.0, count=SAMPLES * len(CAMERAS), candidates=SAMPLES)
        every.set_objects(points, normals, np.arange(len(poses[object_id])))
        clouds, seen = every(poses[object_id])
        precision, coverage = [], []
        for i, pose in enumerate(poses[object_id]):
            hits = np.concatenate([visible_points(mesh, pose, c, rng, 0.0) for c in CAMERAS])
            hits = hits[np.all((hits >= WORKSPACE[0]) & (hits <= WORKSPACE[1]), axis=1)]
            observed = clouds[i, :seen[i]].double().numpy()
            precision.append(cKDTree(hits).query(observed)[0])
            coverage.append(cKDTree(observed).query(hits)[0])
        p, c = np.concatenate(precision) * 1e3, np.concatenate(coverage) * 1e3
        agreement[object_id] = {"poses": len(poses[object_id]), "precision_mm": [round(float(np.median(p)), 2), round(float(np.percentile(p, 95)), 2)],
                                "coverage_mm": [round(float(np.median(c)), 2), round(float(np.percentile(c, 95)), 2)]}
        print(object_id, agreement[object_id])
    result = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "torch_threads": torch.get_num_threads(),
              "envs": args.envs, "timing": timing, "ray_cast_ms_per_object": round(ray_ms, 2),
              "ray_cast_ms_for_all": round(ray_ms * args.envs, 1), "agreement (median, p95)": agreement}
    args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
