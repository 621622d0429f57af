"""How well the discriminator and the energy rank the sampler's own labelled samples (issue 20, item 3).

    .venv/bin/python benchmarks/discriminator_ranking.py --samples /tmp/ycb-se3dif \
        --discriminator /tmp/s20/disc-shipped.pt [--sampler se3dif-compact] [--sides validation,test] [--json FILE]

For each object of the build's chosen split sides (held-out families by default) whose
sampler samples include successes and failures (an object whose collision-free samples have one
label only has no AUC, left out of the means): the AUC of each ranking (the chance that a
success is ranked above a failure) and the success rate of the quarter each ranks first, beside
the rate of all of them. A build's stored samples are what the sampler kept (clear of the cloud,
lowest energy, of four drawn for each), so both rankings are compared on the same kept set. No
trials: the labels are the build's. Prints JSON; means over objects, per family and overall.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import trimesh

from gomp_data.grasps.artifacts import load_grasps
from gomp_data.grasps.se3dif.checkpoints import resolve
from gomp_data.grasps.se3dif.data import surface_cloud
from gomp_data.grasps.se3dif.discriminator import auc, labelled_objects, load_discriminator, scores
from gomp_data.grasps.se3dif.sample import encoded, energies
from gomp_data.grasps.se3dif.train import load
from gomp_data.splits import read_split


def object_row(build: Path, object_id: str, sampler, discriminator, seed: int) -> dict:
    folder = build / "objects" / object_id
    labels = load_grasps(folder / "grasps")
    free = ~labels["collision"]
    T, success = labels["T_obj_grasp"][free], labels["success"][free]
    mesh = trimesh.load(folder / "assets" / "mesh.obj", force="mesh", process=False)
    cloud = surface_cloud(mesh, np.random.default_rng(seed + 1))  # not the cloud the discriminator trained with
    shape, centre = encoded(sampler, cloud, seed)
    ranks = {"energy": -energies(sampler, shape, centre, T), "discriminator": scores(discriminator, cloud, T, seed)}
    quarter = max(1, len(T) // 4)
    row = {"object_id": object_id, "samples": int(len(T)), "success_rate": float(success.mean())}
    for name, value in ranks.items():
        row[f"{name}_auc"] = auc(value, success)
        row[f"{name}_top_quarter_success"] = float(success[np.argsort(-value)[:quarter]].mean())
    return row


def means(rows: list[dict]) -> dict:
    keys = [k for k in rows[0] if k not in ("object_id", "samples", "family")]
    return {"objects": len(rows), **{k: round(float(np.nanmean([r[k] for r in rows])), 3) for k in keys}}  # NaN: one label only


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=Path, required=True)
    parser.add_argument("--discriminator", type=Path, required=True)
    parser.add_argument("--sampler", default="se3dif-compact")
    parser.add_argument("--sides", default="validation,test")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    sampler, _ = load(resolve(args.sampler))
    discriminator, meta = load_discriminator(args.discriminator)
    split = read_split(args.samples)
    labelled = set(labelled_objects(args.samples, min_each=1))
    ids = sorted(i for side in args.sides.split(",") for i in split.side(side) if i in labelled)
    rows = [object_row(args.samples, i, sampler, discriminator, args.seed) | {"family": split.families.get(i, i)} for i in ids]
    families = sorted({r["family"] for r in rows})
    report = {"samples": str(args.samples), "discriminator": str(args.discriminator), "sampler": args.sampler,
              "sides": args.sides, "discriminator_training_objects": len(meta["training_objects"]),
              "overall": means(rows), "families": {f: means([r for r in rows if r["family"] == f]) for f in families},
              "objects": rows}
    text = json.dumps(report, indent=2)
    if args.json:
        args.json.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
