"""How good the field network's grasp is, beside the grasp it was taught: held-out objects at
perturbed references, where the target (the nearest reference's grasp, moved with the object)
is a real top-down grasp.

    .venv/bin/python benchmarks/field_grasps.py --checkpoint CKPT --graspsets OUT [--poses 60]

Per held-out object: median position and closing-axis errors of the predicted grasp, the median
horizontal distance of predicted and target grasps from the object's origin, and how often each
passes the re-grasp tests of a reference (`sim.TopDownRegrasp`: the open gripper clear of the object,
the MuJoCo trial, the table clearance).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from gomp.runners.field_eval import predict
from gomp.envs.observations import partial_cloud
from gomp.field.states import label, perturbed_references
from gomp.runners.field import load
from gomp_data.seeds import derive_seed
from gomp_data.shards import open as open_sets
from gomp_data.sim import RegraspParams, SimObject, TopDownRegrasp


def object_row(net, sets, object_id: str, params: RegraspParams, poses: int, seed: int) -> dict:
    record = sets.record(object_id)
    rng = np.random.default_rng(derive_seed(seed, object_id, "field-grasps"))
    obj = SimObject(sets.local_assets(object_id))
    T = perturbed_references(np.asarray(record["ref_T_world_obj"], dtype=np.float64), poses, rng)
    _, predicted = predict(net, np.stack([partial_cloud(obj.mesh, pose, rng) for pose in T]))
    target = label(T, record)[2]
    regrasp = TopDownRegrasp(obj, params)
    axis = np.abs(np.einsum("ni,ni->n", predicted[:, :3, 0], target[:, :3, 0]))
    return {
        "position_error_mm": 1000 * float(np.median(np.linalg.norm(predicted[:, :3, 3] - target[:, :3, 3], axis=1))),
        "closing_axis_error_deg": float(np.degrees(np.median(np.arccos(np.clip(axis, 0, 1))))),
        "predicted_from_origin_mm": 1000 * float(np.median(np.linalg.norm(predicted[:, :2, 3] - T[:, :2, 3], axis=1))),
        "target_from_origin_mm": 1000 * float(np.median(np.linalg.norm(target[:, :2, 3] - T[:, :2, 3], axis=1))),
        "predicted_success": float(regrasp.run(T, predicted)[1].mean()),
        "target_success": float(regrasp.run(T, target)[1].mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--graspsets", required=True)
    parser.add_argument("--poses", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    net, meta = load(args.checkpoint)
    sets = open_sets(args.graspsets)
    params = RegraspParams.from_build(sets.manifest["build"])
    rows = {o: object_row(net, sets, o, params, args.poses, args.seed) for o in meta["validation_objects"]}
    columns = list(next(iter(rows.values())))
    print("| object | " + " | ".join(columns) + " |")
    print("|---" * (len(columns) + 1) + "|")
    for object_id, row in rows.items():
        print(f"| {object_id} | " + " | ".join(f"{row[c]:.2f}" if "success" in c else f"{row[c]:.0f}" for c in columns) + " |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
