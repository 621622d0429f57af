"""The reference poses of one object: invert, check the table and approach, settle, re-grasp, select.

Writes `references.json` (the layout the issue fixes, nested lists of floats) and, for every
candidate, the arrays of each check in `candidates/*.npy`.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from gomp_data.errors import Rejected
from gomp_data.files import atomic_write_bytes, atomic_write_json, npy_bytes
from gomp_data.grasps.artifacts import load_grasps
from gomp_data.gripper import GripperCollider
from gomp_data.references.inversion import DEFAULT_HOME, invert_grasps
from gomp_data.references.select import deduplicate, farthest_point, keypoint_distance
from gomp_data.sim.objects import SimObject
from gomp_data.sim.regrasp import CLEARANCE, RegraspParams, TopDownRegrasp, lowest_gripper_point
from gomp_data.sim.settle import TABLE_PENETRATION, SettleParams, Settler, lowest_points, rest_on_table
from gomp_data.sim.trial import TrialParams


class NoReference(Rejected):
    """No candidate survived the checks: the object has no graspable resting pose here."""


@dataclass(frozen=True)
class ReferenceParams:
    num_references: int = 10
    home: tuple[float, float, float] = DEFAULT_HOME
    clearance: float = CLEARANCE
    """Fingertips at least this far above the table (m); with `trial`, the re-grasp's parameters
    (`sim.RegraspParams.from_build` reads them back from a build)."""
    pregrasp: float = 0.10
    """Length of the straight approach from above that must be collision-free (m)."""
    approach_step: float = 0.005
    max_candidates: int = 500
    """Successful grasps tried, best scores first: settling and the re-grasp trial cost ~20 ms each."""
    duplicate_radius: float = 0.01
    settle: SettleParams = field(default_factory=SettleParams)
    trial: TrialParams = field(default_factory=TrialParams)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["home"] = list(self.home)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ReferenceParams":
        d = dict(d)
        settle, trial = SettleParams(**d.pop("settle", {})), TrialParams(**d.pop("trial", {}))
        if "home" in d:
            d["home"] = tuple(d["home"])
        return cls(settle=settle, trial=trial, **d)


def approach_is_free(collider: GripperCollider, T_obj_grasp: np.ndarray, length: float, step: float) -> np.ndarray:
    """(N,) the gripper, open, can come straight down its approach axis from `length` above."""
    free = np.ones(len(T_obj_grasp), dtype=bool)
    for s in np.arange(step, length + step / 2, step):
        back = np.eye(4)
        back[2, 3] = -s
        free &= ~collider.in_collision(T_obj_grasp @ back)
    return free


@dataclass
class Checks:
    """Every candidate's path through the checks, written to candidates/*.npy."""

    grasp_index: np.ndarray
    T_ref_initial: np.ndarray
    table_ok: np.ndarray
    T_world_obj: np.ndarray
    drift_m: np.ndarray
    drift_rad: np.ndarray
    linvel: np.ndarray
    angvel: np.ndarray
    stable: np.ndarray
    on_table: np.ndarray
    """The mesh, not only the hulls, rests on the table: nowhere more than TABLE_PENETRATION below it."""
    T_obj_grasp: np.ndarray
    regrasp_ok: np.ndarray

    def counts(self) -> dict:
        return {"candidates": len(self.grasp_index), "table_ok": int(self.table_ok.sum()),
                "settled": int((self.stable & self.on_table).sum()), "regrasp_ok": int(self.regrasp_ok.sum())}


def _best_grasps(labels: dict[str, np.ndarray], limit: int) -> np.ndarray:
    """Indices of the successful grasps, best score first."""
    order = np.argsort(-labels["score"], kind="stable")
    return order[labels["success"][order]][:limit]


def run_checks(assets: Path, grasps: Path, params: ReferenceParams, seed: int) -> Checks:
    """Invert the best grasps, then table check → settling (at rest near where it was put, its mesh
    on the table) → re-grasp, each on the survivors."""
    obj = SimObject(assets)
    labels = load_grasps(Path(grasps))
    order = _best_grasps(labels, params.max_candidates)
    G = labels["T_obj_grasp"][order]
    n = len(G)
    T_ref = rest_on_table(invert_grasps(G, params.home), obj.mesh.vertices)
    table_ok = (lowest_gripper_point(T_ref @ G) >= params.clearance) & approach_is_free(
        obj.collider, G, params.pregrasp, params.approach_step)
    checks = Checks(order, T_ref, table_ok, np.tile(np.eye(4), (n, 1, 1)), *(np.full(n, np.nan) for _ in range(4)),
                    np.zeros(n, dtype=bool), np.zeros(n, dtype=bool), G.copy(), np.zeros(n, dtype=bool))
    idx = np.flatnonzero(table_ok)
    if len(idx):
        s = Settler(obj.xml, params.settle).settle(T_ref[idx], seed=seed)
        for name in ("T_world_obj", "drift_m", "drift_rad", "linvel", "angvel", "stable"):
            getattr(checks, name)[idx] = getattr(s, name)
        checks.on_table[idx] = lowest_points(s.T_world_obj, obj.mesh.vertices) >= -TABLE_PENETRATION
    idx = np.flatnonzero(checks.stable & checks.on_table)
    if len(idx):
        settled = checks.T_world_obj[idx]
        regrasp = TopDownRegrasp(obj, RegraspParams(params.clearance, params.trial))
        checks.T_obj_grasp[idx], checks.regrasp_ok[idx] = regrasp.run(settled, settled @ G[idx])
    return checks


def select(checks: Checks, keypoints: np.ndarray, params: ReferenceParams) -> tuple[np.ndarray, int]:
    """Up to G valid candidates: duplicates (D < radius) merged, then farthest-point sampling in D
    from the one that moved least while settling. Also returns the number of unique poses."""
    valid = np.flatnonzero(checks.regrasp_ok)
    moved = keypoint_distance(checks.T_ref_initial, checks.T_world_obj, keypoints)
    by_stability = valid[np.argsort(moved[valid], kind="stable")]
    unique = deduplicate(checks.T_world_obj, by_stability, keypoints, params.duplicate_radius)
    return unique[farthest_point(checks.T_world_obj[unique], params.num_references, keypoints)], len(unique)


def _reference(checks: Checks, i: int) -> dict:
    return {
        "T_world_obj": checks.T_world_obj[i].tolist(),
        "T_obj_grasp": checks.T_obj_grasp[i].tolist(),
        "T_world_grasp": (checks.T_world_obj[i] @ checks.T_obj_grasp[i]).tolist(),
        "drift_m": float(checks.drift_m[i]),
        "drift_rad": float(checks.drift_rad[i]),
        "linvel": float(checks.linvel[i]),
        "angvel": float(checks.angvel[i]),
        "trial_success": bool(checks.regrasp_ok[i]),
        "candidate": int(i),
    }


def build_references(assets: Path, grasps: Path, out_dir: Path, params: ReferenceParams = ReferenceParams(), seed: int = 0) -> dict:
    """Select up to G references for one object; raises NoReference when none survive."""
    meta = json.loads((Path(assets) / "meta.json").read_text())
    checks = run_checks(assets, grasps, params, seed)
    counts = checks.counts()
    if counts["candidates"] == 0:
        raise NoReference("no successful grasp to invert: the grasps stage found none (object wider than the stroke?)")
    if counts["regrasp_ok"] == 0:
        raise NoReference(f"no graspable resting pose: {counts['candidates']} candidates, {counts['table_ok']} clear of "
                          f"the table, {counts['settled']} settled, {counts['regrasp_ok']} re-grasped")
    for name, values in vars(checks).items():
        atomic_write_bytes(Path(out_dir) / "candidates" / f"{name}.npy", npy_bytes(values))
    picked, unique = select(checks, np.asarray(meta["keypoints"]), params)
    references = [_reference(checks, int(i)) for i in picked]
    summary = counts | {"unique": unique, "kept": len(references), "requested": params.num_references,
                        "fewer_than_requested": len(references) < params.num_references}
    atomic_write_json(Path(out_dir) / "references.json", {
        "table_friction": params.settle.table_friction,
        "home": list(params.home),
        "references": references,
        "summary": summary,
    })
    return summary
