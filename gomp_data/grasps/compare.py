"""Two grasp sources on the same objects, side by side: what each yields for the time it took,
and how much of the other's successful set it reaches.

A user choosing between the sampler and the analytic annotator builds the objects with both
(two build folders) and compares per object: successful grasps per second of the grasps
stage (proposing, the collision check and the MuJoCo trials, the wall time its stage record
holds) and the coverage of each source's successes by the other's (`evaluate.coverage`: within
2 cm and 30°). The time is only known for a local build folder (the record is not part of the
shards, whose bytes must not depend on the machine's speed).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from gomp_data.grasps.se3dif.evaluate import coverage


def stage_seconds(build: str, object_id: str) -> float | None:
    """The grasps stage's wall time for the object, from a local build's record; None elsewhere."""
    try:
        return float(json.loads((Path(build) / "objects" / object_id / "stage-grasps.json").read_text())["seconds"])
    except (OSError, KeyError, TypeError, ValueError):
        return None


def successful(record: dict) -> np.ndarray:
    """(S, 4, 4) the row's grasps that the trial held, object frame."""
    return np.asarray(record["grasp_T_obj_grasp"], dtype=np.float64)[np.asarray(record["grasp_success"], dtype=bool)]


def source_yield(record: dict, seconds: float | None) -> dict:
    successes = int(np.asarray(record["grasp_success"], dtype=bool).sum())
    return {"sampler": record["grasp_sampler"], "successes": successes, "stage_seconds": seconds,
            "successes_per_second": successes / seconds if seconds else None}


def compare_object(object_id: str, a: tuple[dict, float | None], b: tuple[dict, float | None]) -> dict:
    """One object's row: each source's yield and the coverage of each one's successes by the other's."""
    (ra, sa), (rb, sb) = a, b
    ga, gb = successful(ra), successful(rb)
    name_a, name_b = ra["grasp_sampler"], rb["grasp_sampler"]
    return {"object_id": object_id, name_a: source_yield(ra, sa), name_b: source_yield(rb, sb),
            f"coverage_of_{name_b}_by_{name_a}": coverage(ga, gb), f"coverage_of_{name_a}_by_{name_b}": coverage(gb, ga)}


def medians(rows: list[dict]) -> dict:
    """Medians over objects of every figure of the rows (None-valued ones left out)."""
    out: dict = {}
    for key, value in rows[0].items():
        if isinstance(value, dict):
            out[key] = {k: _median([r[key][k] for r in rows]) for k in value if k != "sampler"}
        elif key != "object_id":
            out[key] = _median([r[key] for r in rows])
    return out


def _median(values: list) -> float | None:
    known = [v for v in values if v is not None and np.isfinite(v)]
    return float(np.median(known)) if known else None
