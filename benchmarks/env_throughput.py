"""Throughput of the teacher's environment, and where a control step's time goes.

    .venv/bin/python benchmarks/env_throughput.py --graspsets OUT [--envs 64] [--steps 50] \
        [--objects a,b] [--timestep 0.005] [--threads 2] [--partial-cloud] [--json benchmarks/results-env-throughput.json]

Builds `GompEnv` (teacher observations, rewards, IK, resets included) and steps it with uniform
random actions; reports control steps per second (environments × steps / wall time, the
median of 5 repeats), then the same step taken apart: the IK of every environment, the physics
substeps across the threads, the observations (with `--partial-cloud`, the student's partial
cloud among them, and alone, with the arm's occlusion and the part of it that is the arm's), the
field's reward and success. Also the time to draw the initial states (cached after the first
run) and each object's non-graspable share.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import mujoco
import numpy as np
import torch

from gomp.envs import GompEnv


def timed(fn, repeats: int = 5) -> float:
    """Median seconds of `fn()` over `repeats` runs."""
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        seconds.append(time.perf_counter() - start)
    return float(np.median(seconds))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--graspsets", required=True)
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--objects")
    parser.add_argument("--timestep", type=float, default=None)
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--partial-cloud", action="store_true")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    config = {"threads": args.threads, "partial_cloud": args.partial_cloud} | ({"timestep": args.timestep} if args.timestep else {})
    start = time.perf_counter()
    env = GompEnv(args.graspsets, args.envs, objects=args.objects.split(",") if args.objects else None, **config)
    setup = time.perf_counter() - start
    rng = np.random.default_rng(0)
    actions = torch.from_numpy(rng.uniform(-1, 1, (args.steps, args.envs, 6))).float()

    def rollout() -> None:
        for action in actions:
            env.step(action)

    step = timed(rollout) / args.steps
    n = env.num_envs
    dpos, drot = np.zeros((n, 3)), np.zeros((n, 3))

    def ik() -> None:
        env.ik.targets(env.models, env.data, dpos, drot)

    def physics() -> None:
        list(env.pool.map(lambda i: (mujoco.mj_step(env.models[i], env.data[i], nstep=env.substeps),
                                     mujoco.mj_forward(env.models[i], env.data[i])), range(n)))

    poses = torch.from_numpy(env.state()["T_obj"])
    parts = {"ik_ms": 1000 * timed(ik), "physics_ms": 1000 * timed(physics),
             "observations_ms": 1000 * timed(env.get_observations), "field_ms": 1000 * timed(lambda: env.field.step(poses))}
    if env.observer is not None:
        arm = env.arm.pose(env.data) if env.arm is not None else None
        parts["partial_cloud_ms"] = 1000 * timed(lambda: env.observer(poses, arm))
        if arm is not None:
            parts["of_which_the_arm_ms"] = parts["partial_cloud_ms"] - 1000 * timed(lambda: env.observer(poses))
            parts["arm_pose_ms"] = 1000 * timed(lambda: env.arm.pose(env.data))
    results = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores", "envs": n, "threads": env.cfg.threads or os.cpu_count(),
        "timestep": env.cfg.timestep, "substeps": env.substeps, "objects": [o.object_id for o in env.objects],
        "left_out": env.left_out, "setup_s": setup,
        "non_graspable_share": {o.object_id: len(o.initial.T_world_obj) / max(o.initial.resting, 1) for o in env.objects},
        "control_step_ms": 1000 * step, "env_steps_per_s": n / step, "parts_of_a_step": parts,
    }
    env.close()
    print(json.dumps(results, indent=2))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
