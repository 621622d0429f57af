"""Scoring a grasp sampler the way the annotator labels grasps, against two baselines.

Per object: sampled grasps are checked with the annotator's FCL collision test against the
hulls and its MuJoCo trial; the success rate counts a colliding grasp as a failure. Beside it,
the same figure for the annotator's analytic candidates (from the build's labels: every
antipodal candidate it drew, and apart those that passed its collision check) and for
uniformly random poses near the object (uniform rotation, grasp centre uniform in the object's
box grown by 2 cm). Diversity against the annotator's successful grasps: coverage is the
fraction of them within 2 cm (grasp centres) and 30° of some successful sample; the EMD
matches equal-size random subsets of the two sets one to one, with cost = ‖Δcentre‖ (m) +
(1 − cos θ). θ and the distances treat a grasp and its half turn about the approach axis as the
same grasp (the two fingers are alike).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
import trimesh
from scipy.optimize import linear_sum_assignment

from gomp_data.errors import ConfigError
from gomp_data.grasps.artifacts import load_grasps, load_summary
from gomp_data.grasps.labels import check_grasps
from gomp_data.grasps.se3dif.checkpoints import MAX_OVERSAMPLE
from gomp_data.grasps.se3dif.data import surface_cloud
from gomp_data.grasps.se3dif.discriminator import GraspDiscriminator
from gomp_data.grasps.se3dif.lie import random_rotations
from gomp_data.grasps.se3dif.model import GraspDiffusionField
from gomp_data.grasps.se3dif.sample import sample_grasps
from gomp_data.gripper import TCP_Z
from gomp_data.sim.objects import SimObject
from gomp_data.sim.trial import TrialParams

COVERAGE_DISTANCE, COVERAGE_ANGLE = 0.02, np.radians(30.0)
EMD_SIZE = 500
"""Largest subset size the EMD matches (the assignment is cubic in it)."""
HALF_TURN = np.diag([-1.0, -1.0, 1.0])


def random_poses(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform rotations with the grasp centre uniform in the box grown by 2 cm."""
    R = random_rotations(n, torch.Generator().manual_seed(int(rng.integers(2**31))), torch.float64).numpy()
    centre = rng.uniform(mesh.bounds[0] - 0.02, mesh.bounds[1] + 0.02, (n, 3))
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = centre - TCP_Z * R[:, :, 2]
    return T


def _centres(T: np.ndarray) -> np.ndarray:
    return T[:, :3, 3] + TCP_Z * T[:, :3, 2]


def _cos_angles(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(len A, len B) cos of the rotation angle between grasps, the nearer of B and its half turn."""
    Ra, Rb = A[:, :3, :3], B[:, :3, :3]
    trace = np.einsum("aij,bij->ab", Ra, Rb)
    flipped = np.einsum("aij,bij->ab", Ra, Rb @ HALF_TURN)
    return np.clip((np.maximum(trace, flipped) - 1) / 2, -1.0, 1.0)


def coverage(samples: np.ndarray, reference: np.ndarray) -> float:
    """Fraction of `reference` grasps within 2 cm and 30° of some sample."""
    if not len(reference):
        return float("nan")
    if not len(samples):
        return 0.0
    near = np.linalg.norm(_centres(reference)[:, None] - _centres(samples)[None], axis=-1) <= COVERAGE_DISTANCE
    near &= _cos_angles(reference, samples) >= np.cos(COVERAGE_ANGLE)
    return float(near.any(axis=1).mean())


def emd(samples: np.ndarray, reference: np.ndarray, rng: np.random.Generator) -> float:
    """Mean matched cost between equal-size random subsets (at most EMD_SIZE) of the two sets."""
    m = min(len(samples), len(reference), EMD_SIZE)
    if m == 0:
        return float("nan")
    a = samples[rng.choice(len(samples), m, replace=False)]
    b = reference[rng.choice(len(reference), m, replace=False)]
    cost = np.linalg.norm(_centres(a)[:, None] - _centres(b)[None], axis=-1) + 1 - _cos_angles(a, b)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].mean())


def evaluate_object(net: GraspDiffusionField, build: Path, object_id: str, n: int, seed: int,
                    trial: TrialParams = TrialParams(), discriminator: GraspDiscriminator | None = None,
                    max_oversample: int = MAX_OVERSAMPLE) -> dict:
    """One object's figures: the sampler's as the build samples (ranked by `discriminator` when
    given, clear of the hulls first), the analytic candidates' and random poses'."""
    folder = Path(build) / "objects" / object_id
    if load_summary(folder / "grasps").sampler != "analytic":
        raise ConfigError(f"{build}: the grasps of {object_id} are not the analytic annotator's; "
                          "evaluate against a build made with --grasp-sampler analytic")
    obj = SimObject(folder / "assets")
    collider, xml, mesh = obj.collider, obj.xml, obj.mesh
    rng = np.random.default_rng(seed)
    cloud = surface_cloud(mesh, rng)
    start = time.perf_counter()
    grasps = sample_grasps(net, cloud, n, seed, discriminator=discriminator, collides=collider.in_collision,
                           max_oversample=max_oversample)
    seconds = time.perf_counter() - start
    checked = check_grasps(xml, collider, grasps, trial)
    labels = load_grasps(folder / "grasps")
    annotated = labels["T_obj_grasp"][labels["success"] & ~labels["collision"]]
    good = grasps[checked["success"]]
    uniform = check_grasps(xml, collider, random_poses(mesh, n, rng), trial)
    return {
        "object_id": object_id,
        "samples": n,
        "success_rate": float(checked["success"].mean()),
        "collision_free_rate": float((~checked["collision"]).mean()),
        "coverage": coverage(good, annotated),
        "emd": emd(good, annotated, rng),
        "sampling_seconds": seconds,
        "grasps_per_second": n / seconds,
        "analytic_success_rate": float(labels["success"].mean()),
        "analytic_collision_free_success_rate": float(labels["success"][~labels["collision"]].mean()),
        "analytic_candidates": int(len(labels["success"])),
        "random_success_rate": float(uniform["success"].mean()),
        "random_collision_free_rate": float((~uniform["collision"]).mean()),
    }


def summarise(rows: list[dict]) -> dict:
    """Means over objects (each object weighs the same), and the overall sampling rate."""
    keys = ("success_rate", "collision_free_rate", "coverage", "emd", "analytic_success_rate",
            "analytic_collision_free_success_rate", "random_success_rate", "random_collision_free_rate")
    summary = {k: float(np.nanmean([r[k] for r in rows])) for k in keys}
    summary["grasps_per_second"] = sum(r["samples"] for r in rows) / sum(r["sampling_seconds"] for r in rows)
    return summary
