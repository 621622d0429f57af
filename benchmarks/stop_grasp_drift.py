"""Why a student's grasp holds less often a few steps into an episode than at its first view
(issue 19: the closed loop's grasp after a stop against the direct grasp).

    .venv/bin/python benchmarks/stop_grasp_drift.py --student STUDENT.pt --graspsets OUT [--objects a,b] \
        [--episodes 16] [--steps 6] [--env '{"starts": "perturbed", "perturbation": 0.3}'] [--memoryless] [--still] [--json FILE]

The closed loop's environments (`student_eval.loop_env`), one episode per environment at a time,
the student acting for `--steps` steps. At each step k the top-down re-grasp trial is run, at
the object's pose then, on (a) the grasp the student predicts at step k (what a stop at k tries)
and (b) its step-0 grasp moved with the object to step k (the direct grasp, had the object been
followed). Per object and step: both rates, how far the object moved from its first pose, and
how far the step-k grasp lies from the step-0 one in the object's frame (position, angle).
Where (a) falls and (b) does not, the prediction drifted; where both fall, the object did.
`--memoryless` empties the student's memory before every step, so that each prediction is a
first view's: what the drift owes to the memory rather than to the cloud drawn anew each step;
`--still` steps with zero actions, so that the hand stays at home: what it owes to the hand's
moves, which reach the grasp head through the proprioception.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from gomp.modules.graspability import grasp_poses
from gomp.runners.student_eval import build_student, grasp_trials, loop_env, read_student, try_grasps
from gomp_data import shards
from gomp_data.poses import rotation_angle


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--student", type=Path, required=True)
    parser.add_argument("--graspsets", required=True)
    parser.add_argument("--objects", default=None, help="default: the student's training objects")
    parser.add_argument("--episodes", type=int, default=16, help="per object")
    parser.add_argument("--steps", type=int, default=6)
    parser.add_argument("--env", default='{"starts": "perturbed", "perturbation": 0.3}')
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--memoryless", action="store_true")
    parser.add_argument("--still", action="store_true")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    student, sets = read_student(args.student), shards.open(args.graspsets)
    objects = args.objects.split(",") if args.objects else student["training_objects"]
    env = loop_env(student, sets, objects, args.episodes, args.seed, json.loads(args.env))
    trials = grasp_trials(env, sets)
    ids = np.arange(env.num_envs)
    names = [env.slot[i].object_id for i in ids]
    model = build_student(student, env.get_observations())
    model.reset()
    obs = env.get_observations()
    rows = []
    for step in range(args.steps + 1):
        if args.memoryless:
            model.reset()
        with torch.no_grad():
            actions = model(obs)
        grasps, poses = grasp_poses(model.graspability), env.state()["T_obj"]
        if step == 0:
            first_pose, first_grasp = poses.copy(), grasps.copy()
            in_object = np.linalg.inv(first_pose) @ first_grasp  # the step-0 grasp in the object's frame
        now_in_object = np.linalg.inv(poses) @ grasps
        followed = poses @ in_object
        held_now = try_grasps(trials, names, poses, grasps)
        held_followed = try_grasps(trials, names, poses, followed)
        for object_id in objects:
            mine = np.array([n == object_id for n in names])
            rows.append({
                "object_id": object_id, "step": step, "episodes": int(mine.sum()),
                "predicted_now_holds": float(held_now[mine].mean()), "first_grasp_followed_holds": float(held_followed[mine].mean()),
                "object_moved_mm": float(np.median(1e3 * np.linalg.norm(poses[mine, :3, 3] - first_pose[mine, :3, 3], axis=1))),
                "object_turned_deg": float(np.median([np.degrees(rotation_angle(poses[i, :3, :3], first_pose[i, :3, :3]))
                                                      for i in np.flatnonzero(mine)])),
                "grasp_shift_mm": float(np.median(1e3 * np.linalg.norm(now_in_object[mine, :3, 3] - in_object[mine, :3, 3], axis=1))),
                "grasp_turn_deg": float(np.median([np.degrees(rotation_angle(now_in_object[i, :3, :3], in_object[i, :3, :3]))
                                                   for i in np.flatnonzero(mine)])),
                "grasp_height_mm": float(np.median(1e3 * grasps[mine, 2, 3])),
                "first_grasp_height_now_mm": float(np.median(1e3 * followed[mine, 2, 3]))})
            print({k: round(v, 3) if isinstance(v, float) else v for k, v in rows[-1].items()})
        obs, _, _, _ = env.step(torch.zeros_like(actions) if args.still else actions)
    env.close()
    if args.json:
        args.json.write_text(json.dumps({"student": str(args.student), "graspsets": args.graspsets, "env": json.loads(args.env),
                                         "seed": args.seed, "memoryless": args.memoryless, "still": args.still,
                                         "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
