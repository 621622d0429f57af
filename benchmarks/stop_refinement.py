"""Does refining the predicted grasp with the SE(3)-diffusion sampler raise the grasp success
after a stop, and at what cost per decision? (issue 19, item 5)

    .venv/bin/python benchmarks/stop_refinement.py --checkpoint FIELD.pt --graspsets OUT [--split test] [--json FILE]

At the transition validation's poses (`gomp eval --task field`: random resting poses and
perturbed references, each seen as one partial cloud), the field network predicts d̄ and a grasp;
a stop is a pose with d̄ < ε (ε chosen as the field evaluation chooses it, from the predicted
grasp's labels). Each pose's predicted grasp and its refinement (`GraspRefiner`) are both tried in
the top-down re-grasp (`sim.TopDownRegrasp`), and the nearest reference's grasp moved with the
object (the heads' target) beside them. Reported per object and overall: success of each at the
stops and at every perturbed reference, and the median time of one refinement.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from gomp.envs.observations import partial_cloud
from gomp.field.states import object_states
from gomp.modules.grasp_refinement import GraspRefiner, RefineConfig
from gomp.runners.field import load
from gomp.runners.field_eval import choose_epsilon, predict
from gomp_data.seeds import derive_seed
from gomp_data.shards import open as open_sets
from gomp_data.sim import RegraspParams, SimObject, TopDownRegrasp

GRASPS = ("predicted", "refined", "taught")


def object_poses(net, refiner: GraspRefiner, sets, object_id: str, params: RegraspParams, resting: int, perturbed: int,
                 seed: int) -> dict[str, np.ndarray]:
    """One object's poses: kind, predicted d̄, whether each grasp held, and the refinement times."""
    record = sets.record(object_id)
    rng = np.random.default_rng(derive_seed(seed, object_id, "stop-refinement"))
    obj = SimObject(sets.local_assets(object_id))
    states = object_states(record, obj, resting, perturbed, rng)
    clouds = np.stack([partial_cloud(obj.mesh, T, rng) for T in states.T_world_obj])
    dbar, predicted = predict(net, clouds)
    refined, seconds = [], []
    for cloud, grasp in zip(clouds, predicted):
        start = time.perf_counter()
        refined.append(refiner(cloud, grasp))
        seconds.append(time.perf_counter() - start)
    trial = TopDownRegrasp(obj, params)
    held = {name: trial.run(states.T_world_obj, T)[1]
            for name, T in zip(GRASPS, (predicted, np.stack(refined), states.T_world_grasp))}
    return {"kind": states.kind, "dbar": dbar, "seconds": np.array(seconds)} | {f"held_{k}": v for k, v in held.items()}


def rates(poses: dict[str, np.ndarray], mask: np.ndarray) -> dict:
    return {"poses": int(mask.sum())} | {name: float(poses[f"held_{name}"][mask].mean()) if mask.any() else None
                                         for name in GRASPS}


def report(parts: dict[str, dict[str, np.ndarray]], epsilon: float) -> dict:
    def of(poses):
        return {"stops": rates(poses, poses["dbar"] < epsilon), "perturbed_references": rates(poses, poses["kind"] == 1),
                "all": rates(poses, np.ones(len(poses["dbar"]), dtype=bool))}

    every = {k: np.concatenate([p[k] for p in parts.values()]) for k in next(iter(parts.values()))}
    return {"epsilon": epsilon, "refine_ms_median": 1000 * float(np.median(every["seconds"])),
            "overall": of(every), "objects": {o: of(p) for o, p in parts.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, required=True, help="a field network (gomp train --task field)")
    parser.add_argument("--graspsets", required=True)
    parser.add_argument("--split", default="test", choices=("test", "validation", "training"))
    parser.add_argument("--resting", type=int, default=50, help="random resting poses per object")
    parser.add_argument("--perturbed", type=int, default=50, help="perturbed references per object")
    parser.add_argument("--draws", type=int, default=RefineConfig.draws)
    parser.add_argument("--sigma", type=float, default=RefineConfig.sigma)
    parser.add_argument("--sampler", default=RefineConfig.sampler)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    net, meta = load(args.checkpoint)
    sets = open_sets(args.graspsets)
    params = RegraspParams.from_build(sets.manifest["build"])
    refiner = GraspRefiner(RefineConfig(args.sampler, args.draws, args.sigma, args.seed), params.clearance)
    objects = [o for o in meta["split"][args.split] if o in sets.object_ids]
    parts = {o: object_poses(net, refiner, sets, o, params, args.resting, args.perturbed, args.seed) for o in objects}
    every = np.concatenate([p["dbar"] for p in parts.values()])
    epsilon = choose_epsilon(every, np.concatenate([p["held_predicted"] for p in parts.values()]))
    result = report(parts, epsilon) | {"checkpoint": str(args.checkpoint), "graspsets": args.graspsets, "split": args.split,
                                       "sampler": args.sampler, "draws": args.draws, "sigma": args.sigma}
    print(f"ε = {epsilon:.3f}; one refinement: {result['refine_ms_median']:.0f} ms (median)")
    print("| object | stops | predicted | refined | taught | perturbed references | predicted | refined | taught |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, row in [("all", result["overall"])] + list(result["objects"].items()):
        cells = [f"{row[s]['poses']} | " + " | ".join("—" if row[s][g] is None else f"{row[s][g]:.0%}" for g in GRASPS)
                 for s in ("stops", "perturbed_references")]
        print(f"| {name} | " + " | ".join(cells) + " |")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
