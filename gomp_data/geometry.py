"""Geometry conventions shared by every stage (DESIGN.md): keypoints, poses."""

from __future__ import annotations

import itertools

import numpy as np


def bbox_keypoints(bbox_min, bbox_max) -> np.ndarray:
    """The 8 corners of the object-frame bounding box, (8, 3), in a fixed order (x slowest)."""
    lo, hi = np.asarray(bbox_min, dtype=np.float64), np.asarray(bbox_max, dtype=np.float64)
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i, j, k in itertools.product((0, 1), repeat=3)])
