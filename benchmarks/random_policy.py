"""The random policy's success on the teacher's starts: the floor a learning check must clear.

    .venv/bin/python benchmarks/random_policy.py --graspsets OUT [--objects a,b] [--envs 64] [--steps 1000] \
        [--std 0.5] [--env '{"starts": "perturbed", "perturbation": 0.3, "episode_steps": 100}']

Steps `GompEnv` (the training's stage: loose at-rest speeds, the first action scale) with
Gaussian actions of mean 0 and std `--std` (a fresh teacher's, `TeacherConfig.init_std`),
clipped to [−1, 1], and reports over the episodes that ended: success, tipped ≥ 45°, the
hand's final distance to the object.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from gomp.envs import GompEnv
from gomp.runners.teacher import TURNED


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--graspsets", required=True)
    parser.add_argument("--objects")
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--std", type=float, default=0.5)
    parser.add_argument("--env", default="{}", help="EnvConfig fields, JSON")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    env = GompEnv(args.graspsets, args.envs, objects=args.objects.split(",") if args.objects else None, seed=args.seed,
                  **json.loads(args.env))
    rng = np.random.default_rng(args.seed)
    try:
        for _ in range(args.steps):
            env.step(torch.from_numpy(np.clip(rng.normal(0.0, args.std, (args.envs, 6)), -1, 1)).float())
        episodes = list(env.episodes)
    finally:
        env.close()
    print(json.dumps({"episodes": len(episodes), "success_rate": float(np.mean([e["success"] for e in episodes])),
                      "tipped": float(np.mean([e["turned_deg"] >= TURNED for e in episodes])),
                      "final_reach_m": float(np.mean([e["final_reach_m"] for e in episodes]))}))


if __name__ == "__main__":
    main()
