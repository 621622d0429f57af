"""The reference poses of one object: invert, check the table and approach, settle, re-grasp, select.

Writes `references.json` (the layout the issue fixes, nested lists of floats) and, for every
candidate, the arrays of each check in `candidates/*.npy`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from gomp_data.errors import GompDataError
from gomp_data.files import atomic_write_bytes, atomic_write_json, npy_bytes
from gomp_data.grasps.annotate import load_assets, load_grasps
from gomp_data.grasps.trial import GraspTrial, TrialParams
from gomp_data.gripper import GripperCollider
from gomp_data.references.inversion import DEFAULT_HOME, invert_grasps, lowest_gripper_point, nearest_top_down, rest_on_table
from gomp_data.references.select import deduplicate, farthest_point, keypoint_distance
from gomp_data.references.settle import SettleParams, Settler


class NoReference(GompDataError):
    """No candidate survived the checks: the object has no graspable resting pose here."""


@dataclass(frozen=True)
class ReferenceParams:
    num_references: int = 10
    home: tuple[float, float, float] = DEFAULT_HOME
    clearance: float = 0.005
    """Fingertips at least this far above the table (m)."""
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


def build_references(assets: Path, grasps: Path, out_dir: Path, params: ReferenceParams = ReferenceParams(), seed: int = 0) -> dict:
    """Select up to G references for one object; raises NoReference when none survive."""
    meta, mesh, hulls = load_assets(Path(assets))
    labels = load_grasps(Path(grasps))
    keypoints = np.asarray(meta["keypoints"])
    order = np.argsort(-labels["score"], kind="stable")
    order = order[labels["success"][order]][: params.max_candidates]
    G = labels["T_obj_grasp"][order]

    T_ref = rest_on_table(invert_grasps(G, params.home), mesh.vertices)
    collider = GripperCollider(hulls)
    table_ok = (lowest_gripper_point(T_ref @ G) >= params.clearance) & approach_is_free(collider, G, params.pregrasp, params.approach_step)

    n = len(G)
    settled_T = np.tile(np.eye(4), (n, 1, 1))
    drift_m, drift_rad, linvel, angvel = (np.full(n, np.nan) for _ in range(4))
    stable, regrasp = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    G_settled = G.copy()
    idx = np.flatnonzero(table_ok)
    if len(idx):
        s = Settler(Path(assets) / "object.xml", params.settle).settle(T_ref[idx], seed=seed)
        settled_T[idx], drift_m[idx], drift_rad[idx], linvel[idx], angvel[idx], stable[idx] = (
            s.T_world_obj, s.drift_m, s.drift_rad, s.linvel, s.angvel, s.stable)
    idx = np.flatnonzero(stable)
    if len(idx):
        top_down = nearest_top_down(settled_T[idx] @ G[idx])
        G_settled[idx] = np.linalg.inv(settled_T[idx]) @ top_down
        clear = lowest_gripper_point(top_down) >= params.clearance
        trial = GraspTrial(Path(assets) / "object.xml", params.trial).run(G_settled[idx], T_world_obj=settled_T[idx])
        regrasp[idx] = trial.success & clear

    valid = np.flatnonzero(regrasp)
    settle_D = keypoint_distance(T_ref, settled_T, keypoints)
    counts = {"candidates": int(n), "table_ok": int(table_ok.sum()), "settled": int(stable.sum()), "regrasp_ok": int(regrasp.sum())}
    arrays = {"grasp_index": order, "T_ref_initial": T_ref, "table_ok": table_ok, "T_world_obj": settled_T, "drift_m": drift_m,
              "drift_rad": drift_rad, "linvel": linvel, "angvel": angvel, "stable": stable, "T_obj_grasp": G_settled, "regrasp_ok": regrasp}
    for name, values in arrays.items():
        atomic_write_bytes(Path(out_dir) / "candidates" / f"{name}.npy", npy_bytes(values))
    if not len(valid):
        raise NoReference(f"no graspable resting pose: {counts}")

    by_stability = valid[np.argsort(settle_D[valid], kind="stable")]
    unique = deduplicate(settled_T, by_stability, keypoints, params.duplicate_radius)
    picked = unique[farthest_point(settled_T[unique], params.num_references, keypoints)]
    references = [
        {
            "T_world_obj": settled_T[i].tolist(),
            "T_obj_grasp": G_settled[i].tolist(),
            "T_world_grasp": (settled_T[i] @ G_settled[i]).tolist(),
            "drift_m": float(drift_m[i]),
            "drift_rad": float(drift_rad[i]),
            "linvel": float(linvel[i]),
            "angvel": float(angvel[i]),
            "trial_success": bool(regrasp[i]),
            "candidate": int(i),
        }
        for i in picked
    ]
    summary = counts | {"unique": int(len(unique)), "kept": len(references), "requested": params.num_references,
                        "fewer_than_requested": len(references) < params.num_references}
    atomic_write_json(Path(out_dir) / "references.json", {
        "table_friction": params.settle.table_friction,
        "home": list(params.home),
        "references": references,
        "summary": summary,
    })
    return summary
