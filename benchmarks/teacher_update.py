"""Cost of one PPO minibatch step of the teacher's networks by point-encoder size (issue 18).

The learning half of a teacher iteration (8 epochs × 4 minibatches of 160 samples at 64
environments) was 80% of its time; this times forward, backward and Adam of the actor
(`PointCloudModel`) and the critic (rsl_rl's `MLPModel`) at the observation shapes `GompEnv`
gives, for several encoder sizes and with no cloud at all. Medians of 5 rounds of 32 steps.

    .venv/bin/python benchmarks/teacher_update.py [--out benchmarks/results-teacher-update.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import torch
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from gomp.modules.point_model import PointCloudModel
from gomp.runners.teacher import runner_config, TeacherConfig

BATCH = 160
ENCODERS = ((128, (32, 64, 64)), (64, (32, 64, 64)), (128, (32, 64)), (64, (32, 64)), (64, (16, 32, 64)), (0, None))


def step_ms(points: int, widths: tuple[int, ...] | None, rounds: int = 5, steps: int = 32) -> float:
    obs = TensorDict({"policy": torch.randn(BATCH, 44), "cloud": torch.randn(BATCH, 512, 3) * 0.05,
                      "privileged": torch.randn(BATCH, 11)}, batch_size=[BATCH])
    cfg = runner_config(TeacherConfig())
    groups, mlp = cfg["obs_groups"], dict(hidden_dims=[256, 256, 128], activation="elu", obs_normalization=True)
    distribution = cfg["actor"]["distribution_cfg"]
    actor = (PointCloudModel(obs, groups, "actor", 6, **mlp, distribution_cfg=distribution, points=points, point_widths=widths)
             if points else MLPModel(obs, {"actor": ["policy"]}, "actor", 6, **mlp, distribution_cfg=distribution))
    critic = MLPModel(obs, groups, "critic", 1, **mlp)
    optimiser = torch.optim.Adam([*actor.parameters(), *critic.parameters()], 3e-4)

    def step() -> None:
        loss = actor(obs).pow(2).mean() + critic(obs).pow(2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()

    for _ in range(5):
        step()
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(steps):
            step()
        times.append((time.perf_counter() - start) / steps * 1e3)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="benchmarks/results-teacher-update.json")
    args = parser.parse_args()
    rows = []
    for points, widths in ENCODERS:
        ms = step_ms(points, widths)
        rows.append({"points": points, "widths": widths, "minibatch_step_ms": round(ms, 1),
                     "learning_s_per_iteration": round(ms * 32 / 1e3, 2)})
        print(f"points {points:3d} widths {str(widths):13s} {ms:5.1f} ms a minibatch step, {ms * 32 / 1e3:.2f} s an iteration's learning")
    result = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "torch_threads": torch.get_num_threads(),
              "batch": BATCH, "rows": rows}
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
