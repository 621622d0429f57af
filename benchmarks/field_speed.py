"""Benchmark of the graspability field: one batched step for 4096 environments × 10 references × 8 keypoints.

    .venv/bin/python benchmarks/field_speed.py [--device cuda]

Times `GraspabilityField.step` (keypoint distance to every reference, soft-min, anchor term,
shaped reward, normalisation, stopping window) and `pose_distance` alone, float32, median of
200 calls after 20 warm-up calls, with torch's default intra-op threads (the machine's cores).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import torch

from gomp.field import GraspabilityField, pose_distance


def random_poses(generator: torch.Generator, n: int, device: str) -> torch.Tensor:
    q = torch.randn(n, 4, generator=generator)
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    R = torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                     2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                     2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1).reshape(n, 3, 3)
    T = torch.eye(4).repeat(n, 1, 1)
    T[:, :3, :3], T[:, :3, 3] = R, torch.rand(n, 3, generator=generator) * 0.4
    return T.to(device)


def median_ms(fn, device: str, calls: int = 200) -> float:
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    for _ in range(20):
        fn()
    sync()
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - start)
    return float(np.median(times) * 1e3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--envs", type=int, default=4096)
    args = parser.parse_args()
    B, G, K = args.envs, 10, 8
    g = torch.Generator().manual_seed(0)
    refs = random_poses(g, B * G, args.device).reshape(B, G, 4, 4)
    poses = random_poses(g, B, args.device)
    half = torch.rand(B, 1, 3, generator=g).to(args.device) * 0.1 + 0.02
    corners = torch.tensor([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=torch.float32, device=args.device)
    keypoints = corners[None] * half
    field = GraspabilityField(refs, keypoints, torch.linalg.vector_norm(2 * half[:, 0], dim=-1))
    field.reset(poses)
    report = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "device": args.device,
              "torch_threads": torch.get_num_threads(), "envs": B, "references": G, "keypoints": K,
              "pose_distance_ms": median_ms(lambda: pose_distance(poses, refs, keypoints), args.device),
              "field_step_ms": median_ms(lambda: field.step(poses), args.device)}
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
