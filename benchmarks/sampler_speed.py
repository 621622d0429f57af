"""Cost of the SE(3)-diffusion sampler's two configurations on this machine: parameters, one
training step (DSM with double backward + SDF loss, the default batch of 8 objects × 32
grasps) and sampling rate (annealed Langevin, all its gradient evaluations), medians.

    .venv/bin/python benchmarks/sampler_speed.py --report benchmarks/results-sampler-speed.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from gomp_data.grasps.se3dif.lie import random_rotations
from gomp_data.grasps.se3dif.model import CONFIGS, GraspDiffusionField, parameter_count
from gomp_data.grasps.se3dif.sample import sample_grasps
from gomp_data.grasps.se3dif.train import TrainConfig, losses


def train_step_seconds(net: GraspDiffusionField, repeats: int) -> float:
    c, t = net.config, TrainConfig()
    g = torch.Generator().manual_seed(0)
    B, G = t.objects_per_step, t.grasps_per_object
    batch = {"cloud": torch.randn(B, c.cloud_points, 6, generator=g), "R": random_rotations(B * G, g).reshape(B, G, 3, 3),
             "t": torch.randn(B, G, 3, generator=g), "sdf_points": torch.randn(B, t.sdf_points, 3, generator=g),
             "sdf": torch.randn(B, t.sdf_points, generator=g)}
    optimiser = torch.optim.Adam(net.parameters())
    times = []
    for _ in range(repeats + 1):
        start = time.perf_counter()
        dsm, sdf = losses(net, batch, g)
        optimiser.zero_grad()
        (dsm + sdf).backward()
        optimiser.step()
        times.append(time.perf_counter() - start)
    return float(np.median(times[1:]))


def grasps_per_second(net: GraspDiffusionField, n: int, repeats: int) -> float:
    cloud = np.random.default_rng(0).normal(0.0, 0.05, (4096, 6))
    times = []
    for seed in range(repeats):
        start = time.perf_counter()
        sample_grasps(net, cloud, n, seed)
        times.append(time.perf_counter() - start)
    return n / float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--report", type=Path, default=Path(__file__).with_name("results-sampler-speed.json"))
    args = parser.parse_args()
    report = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "torch_threads": torch.get_num_threads(), "configs": {}}
    for name, config in CONFIGS.items():
        net = GraspDiffusionField(config)
        report["configs"][name] = {
            "parameters": parameter_count(net),
            "gradient_evaluations_per_grasp": (config.sampling_steps + 1) * config.oversample,
            "train_step_seconds": train_step_seconds(net, args.repeats),
            "grasps_per_second": grasps_per_second(net, 200 if name == "compact" else 50, args.repeats),
        }
    print(json.dumps(report, indent=2))
    args.report.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
