"""The arm's occlusion in the student's partial clouds (`gomp.envs.occlusion`, issue 19): its cost
per step for N environments, how much of the object it hides, and its agreement with MuJoCo's
ray cast, on states where the hand is at the object.

    .venv/bin/python benchmarks/arm_occlusion.py --graspsets OUT [--objects a,b] [--envs 64] [--steps 60] \
        [--json benchmarks/results-arm-occlusion.json]

The hand-coded pusher of `scripted_push.py` drives every environment's hand from home down to its
object and pushes it (near-push starts), so the steps cover the approach, the contact and the
lift. At each step: the partial clouds of all N environments with the arm's pose and without
(median of 3 calls each, on the same candidates), the time to read the arm's pose from the
MjData, and the share of the candidate points the cameras saw that the arm hid. Every tenth
step, a few environments' whole surface samples are put to MuJoCo's ray cast (`ray_cast_hidden`)
and to `hidden`: the share of (point, camera) pairs on which the two disagree.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from scripted_push import Pusher  # noqa: E402

from gomp.envs import GompEnv  # noqa: E402
from gomp.envs.observations import CAMERAS  # noqa: E402
from gomp.envs.occlusion import hidden, ray_cast_hidden  # noqa: E402
from gomp_data import shards  # noqa: E402

CHECKED_ENVS = 4
"""Environments put to MuJoCo's ray cast at a checked step (one ray per point and camera)."""


def median_ms(fn, repeats: int = 3):
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times), out


def same_candidates(env: GompEnv, draw: torch.Tensor, T: np.ndarray, arm):
    """The partial clouds from the observer's random state `draw`, so that calls with the arm and
    without try the same candidates."""
    env.observer.generator.set_state(draw)
    return env.observer(T, arm)


def disagreement(env: GompEnv, arm, ids) -> tuple[float, float]:
    """On environments `ids`' every surface sample: the share of (point, camera) pairs where
    `hidden` and MuJoCo's ray cast differ, and the share the ray cast finds hidden."""
    T = torch.as_tensor(env.state()["T_obj"], dtype=torch.float32)
    local = env.observer.points[env.observer.object]
    world = torch.baddbmm(T[:, None, :3, 3], local, T[:, :3, :3].transpose(1, 2))
    ours = hidden(env.observer.cameras.eyes, env.observer.cameras.axes, world, world, arm)
    eyes = np.array([c.position for c in CAMERAS])
    differ, behind = [], []
    for i in ids:
        theirs = ray_cast_hidden(env.models[i], env.data[i], env.slot[i].scene.body, eyes, world[i].double().numpy())
        differ.append((ours[i].numpy() != theirs).mean())
        behind.append(theirs.mean())
    return float(np.mean(differ)), float(np.mean(behind))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graspsets", required=True)
    parser.add_argument("--objects", default="book,bookend,bottle,cracker_box")
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results-arm-occlusion.json"))
    args = parser.parse_args()
    sets = shards.open(args.graspsets)
    env = GompEnv(sets, args.envs, objects=args.objects.split(","), seed=args.seed, partial_cloud=True,
                  starts="perturbed", perturbation=0.3, episode_steps=10 * args.steps)
    pusher = Pusher(env, tilt=0.0, done=6.0, seed=args.seed)
    state, cloud = env.state(), env.get_observations()["cloud"].double().numpy()
    for i in range(env.num_envs):
        pusher.replan(i, state["T_obj"][i], cloud[i])
    rows, checks = [], []
    for step in range(args.steps):
        state = env.state()
        T = state["T_obj"]
        read_ms, arm = median_ms(lambda: env.arm.pose(env.data))
        draw = env.observer.generator.get_state()
        with_ms, (_, seen_with) = median_ms(lambda: same_candidates(env, draw, T, arm))
        without_ms, (_, seen_without) = median_ms(lambda: same_candidates(env, draw, T, None))
        near = np.linalg.norm(state["tcp"] - T[:, :3, 3], axis=1) < 0.15
        hid = 1 - seen_with.double() / seen_without.double().clamp_min(1)
        rows.append({"step": step, "ms_with_arm": round(with_ms, 2), "ms_without": round(without_ms, 2),
                     "ms_arm_pose": round(read_ms, 2), "hands_within_15cm": int(near.sum()),
                     "hidden_share_near": round(float(hid[torch.as_tensor(near)].mean()) if near.any() else 0.0, 4)})
        if step % 10 == 9:
            differ, behind = disagreement(env, arm, range(CHECKED_ENVS))
            checks.append({"step": step, "disagreeing_pairs": round(differ, 5), "hidden_pairs_by_ray_cast": round(behind, 4)})
            print(checks[-1])
        print(rows[-1])
        env.step(torch.as_tensor(pusher.actions(state, env.get_observations()["cloud"].double().numpy()), dtype=torch.float32))
    env.close()
    near_rows = [r for r in rows if r["hands_within_15cm"] > args.envs // 2]

    def summary(key: str, among: list[dict]) -> dict:
        values = [r[key] for r in among]
        return {"median": round(statistics.median(values), 2), "p90": round(float(np.percentile(values, 90)), 2)} if values else {}

    result = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "torch_threads": torch.get_num_threads(),
              "envs": args.envs, "objects": args.objects.split(","), "steps": args.steps,
              "all_steps": {k: summary(k, rows) for k in ("ms_with_arm", "ms_without", "ms_arm_pose")},
              "steps_with_most_hands_near": len(near_rows),
              "near_steps": {k: summary(k, near_rows) for k in ("ms_with_arm", "ms_without", "ms_arm_pose", "hidden_share_near")},
              "ray_cast_checks": checks, "rows": rows}
    args.json.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "rows"}, indent=1))


if __name__ == "__main__":
    main()
