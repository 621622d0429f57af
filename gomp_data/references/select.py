"""Keypoint distance between object poses, deduplication, and farthest-point selection."""

from __future__ import annotations

import numpy as np


def keypoint_distance(T_a: np.ndarray, T_b: np.ndarray, keypoints: np.ndarray) -> np.ndarray:
    """D (..., ) = mean over keypoints of ‖T_a p − T_b p‖ (DESIGN.md), broadcasting over poses."""
    pa = np.einsum("...ij,kj->...ki", T_a[..., :3, :3], keypoints) + T_a[..., None, :3, 3]
    pb = np.einsum("...ij,kj->...ki", T_b[..., :3, :3], keypoints) + T_b[..., None, :3, 3]
    return np.linalg.norm(pa - pb, axis=-1).mean(axis=-1)


def pairwise_distance(T: np.ndarray, keypoints: np.ndarray) -> np.ndarray:
    return keypoint_distance(T[:, None], T[None, :], keypoints)


def deduplicate(T: np.ndarray, order: np.ndarray, keypoints: np.ndarray, radius: float = 0.01) -> np.ndarray:
    """Indices of poses kept when those within `radius` of an earlier one (in `order`) are one."""
    D = pairwise_distance(T, keypoints)
    kept: list[int] = []
    for i in order:
        if all(D[i, j] >= radius for j in kept):
            kept.append(int(i))
    return np.array(kept, dtype=int)


def farthest_point(T: np.ndarray, count: int, keypoints: np.ndarray, first: int = 0) -> np.ndarray:
    """`count` indices by farthest-point sampling in D, starting from `first`."""
    D = pairwise_distance(T, keypoints)
    chosen = [first]
    nearest = D[first].copy()
    while len(chosen) < min(count, len(T)):
        nxt = int(np.argmax(nearest))
        chosen.append(nxt)
        nearest = np.minimum(nearest, D[nxt])
    return np.array(chosen, dtype=int)
