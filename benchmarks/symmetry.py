"""Each object's rotational symmetries (`gomp.field.symmetry`) and what they change in the teacher's task.

    .venv/bin/python benchmarks/symmetry.py --graspsets OUT [--objects a,b] [--max-rise M] [--json FILE]

Per object: the symmetries found (their count; a round axis counts 18 turns), the fit of turns
about the best quarter-turn axis the search found (the excess 95th-percentile nearest-neighbour
distance as a share of the diagonal, against `TOLERANCE`; a duplo's symmetry is a half turn about
another axis), the seconds the search took, and, from its non-graspable starts,
the median turn to the nearest reference with the references as built and closed under the
symmetries (a turn the success test allows 15° of).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from gomp.envs.gomp_env import EnvConfig, _Object
from gomp.field.symmetry import TOLERANCE, _candidate_axes, _Fit, symmetries
from gomp_data import shards
from gomp_data.poses import rotation_angle
from gomp_data.sim import RegraspParams, SimObject

ANGLES = (23.0, 47.0, 60.0, 90.0, 120.0, 133.0, 180.0)


def nearest_turn(starts: np.ndarray, refs: np.ndarray) -> np.ndarray:
    """Per start, the least turn (degrees) to any reference."""
    angle = rotation_angle(torch.from_numpy(starts[:, None, :3, :3]), torch.from_numpy(refs[None, :, :3, :3]))
    return np.degrees(angle.min(1).values.numpy())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--graspsets", required=True)
    parser.add_argument("--objects")
    parser.add_argument("--max-rise", type=float)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    sets = shards.open(args.graspsets)
    regrasp = RegraspParams.from_build(sets.manifest["build"])
    rows = []
    for object_id in args.objects.split(",") if args.objects else sets.object_ids:
        mesh = SimObject(sets.local_assets(object_id)).mesh
        start = time.perf_counter()
        group = symmetries(mesh)
        seconds = time.perf_counter() - start
        fit = _Fit(mesh, 0)
        axis = _candidate_axes(fit)[0]
        obj = _Object(sets, object_id, EnvConfig(symmetric=True, max_rise=args.max_rise), regrasp)  # searches again
        starts = obj.initial.T_world_obj
        row = {"object_id": object_id, "symmetries": len(group), "seconds": seconds,
               "quarter_turn_axis_fit": {str(a): fit(axis, a) for a in ANGLES}, "starts": len(starts)}
        if len(starts):
            row |= {"median_turn_deg_built": float(np.median(nearest_turn(starts, obj.refs))),
                    "median_turn_deg_symmetric": float(np.median(nearest_turn(starts, obj.references()[0])))}
        rows.append(row)
        print(f"{object_id:22s} {len(group):3d} symmetries  {seconds:4.1f} s  fit "
              + " ".join(f"{a:.0f}°:{f:.4f}" for a, f in zip(ANGLES, row["quarter_turn_axis_fit"].values()))
              + (f"  starts {len(starts)}: nearest turn {row['median_turn_deg_built']:.0f}° → "
                 f"{row['median_turn_deg_symmetric']:.0f}°" if len(starts) else "  no starts"), flush=True)
    if args.json:
        args.json.write_text(json.dumps({"graspsets": sets.url, "tolerance": TOLERANCE, "max_rise": args.max_rise,
                                         "objects": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
