"""How far the teacher's task must lift each object: from its non-graspable starts to its references.

    .venv/bin/python benchmarks/start_lift.py --graspsets OUT [--objects a,b] [--json FILE]
        [--symmetric] [--max-rise M] [--drop-region R] [--approach any|fixed]

Every start the environment draws by default is a resting pose where no top-down grasp works,
and every reference is a resting pose where one does, on another face (a turn of ~90°); with
`--approach fixed` a start is any drop outside the references' tolerances, often on their face. Whether a push
and a topple can get there, or the object must be stood up onto a higher face, shows in the
height of its centre of mass: a reference lower than the start is reachable by toppling, one
only higher needs the object lifted against gravity by a closed gripper on an open table. For
each object: drops that came to rest, the share kept as starts, the least rise of the centre of
mass to any reference (median over the starts, cm), and the share of starts with a reference no
higher than themselves (within 5 mm); and the turn and the shift from each start to its
nearest reference by angle (medians; the references closed under the object's symmetries with
`--symmetric`), over the starts the environment keeps with `--max-rise`, `--drop-region` and `--approach`
(`EnvConfig.approach`: "fixed" keeps every drop outside the references' tolerances).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from gomp.envs.gomp_env import EnvConfig, _Object
from gomp.envs.initial import least_rise
from gomp.field.distance import rotation_angle
from gomp_data import shards
from gomp_data.sim import RegraspParams, SimObject

LEVEL = 0.005
"""Rises within 5 mm count as level: resting poses on the same face differ by that much."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--graspsets", required=True)
    parser.add_argument("--objects")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--symmetric", action="store_true")
    parser.add_argument("--max-rise", type=float)
    parser.add_argument("--drop-region", type=float)
    parser.add_argument("--approach", default="any", choices=["any", "fixed"])
    args = parser.parse_args()
    sets = shards.open(args.graspsets)
    config = EnvConfig(symmetric=args.symmetric, max_rise=args.max_rise, drop_region=args.drop_region, approach=args.approach)
    regrasp = RegraspParams.from_build(sets.manifest["build"])
    split = sets.split()
    side = {i: name for name in ("training", "validation", "test") for i in split.side(name)}
    rows = []
    for object_id in args.objects.split(",") if args.objects else sets.object_ids:
        obj = _Object(sets, object_id, config, regrasp)
        starts, refs = obj.initial.T_world_obj, obj.refs
        row = {"object_id": object_id, "side": side.get(object_id, "-"), "resting": obj.initial.resting,
               "non_graspable": len(starts) / max(obj.initial.resting, 1), "references": len(refs)}
        if len(starts) and len(refs):
            rise = least_rise(starts, refs, SimObject(sets.local_assets(object_id)).mesh.center_mass)
            row |= {"median_rise_cm": float(np.median(rise) * 100), "toppling_share": float(np.mean(rise <= LEVEL))}
            row |= nearest_reference(starts, obj.references()[0])
        rows.append(row)
        print(f"{object_id:28s} {row['side']:10s} non-graspable {row['non_graspable']:4.0%} of {row['resting']:3d}"
              + (f"  least rise {row['median_rise_cm']:6.1f} cm  reachable by toppling {row['toppling_share']:4.0%}"
                 + f"  turn {row['median_turn_deg']:5.1f}°  shift {row['median_shift_cm']:5.1f} cm"
                 if "median_rise_cm" in row else ""))
    if args.json:
        settings = {"symmetric": args.symmetric, "max_rise": args.max_rise, "drop_region": args.drop_region,
                    "approach": args.approach}
        args.json.write_text(json.dumps({"graspsets": args.graspsets, **settings, "objects": rows}, indent=1) + "\n")


def nearest_reference(starts: np.ndarray, refs: np.ndarray) -> dict:
    """The median turn (°) from each start (N, 4, 4) to its nearest reference by angle, and the
    shift (cm) to that reference."""
    angles = np.degrees(rotation_angle(torch.from_numpy(starts[:, None, :3, :3]), torch.from_numpy(refs[None, :, :3, :3])).numpy())
    shift = np.linalg.norm(starts[:, :3, 3] - refs[angles.argmin(1), :3, 3], axis=1)
    return {"median_turn_deg": float(np.median(angles.min(1))), "median_shift_cm": float(np.median(shift) * 100)}


if __name__ == "__main__":
    main()
