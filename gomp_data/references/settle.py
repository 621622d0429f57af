"""MuJoCo settling: drop the object a few millimetres onto a table plane and see where it rests.

One model per object (the object's MJCF plus a plane at z = 0), all candidates of a batch
simulated in parallel through `mujoco.rollout` on MuJoCo's threads.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import mujoco.rollout
import numpy as np
from scipy.spatial.transform import Rotation

from gomp_data.simulation import poses_to_qpos, qpos_to_poses, thread_data

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


@dataclass(frozen=True)
class SettleParams:
    table_friction: float = 0.5
    drop_height: float = 0.003
    nudge: float = 0.3
    """rad/s of random spin at the drop, so an object balanced on an edge or a point (an unstable
    equilibrium that a perfect simulation would keep forever) falls over instead of passing."""
    duration: float = 2.0
    timestep: float = 0.002
    max_drift_m: float = 0.05
    max_drift_rad: float = np.deg2rad(15.0)
    max_linvel: float = 0.01
    max_angvel: float = 0.1
    """Thresholds of the paper's success test (§5.1)."""
    threads: int = 0


@dataclass
class Settled:
    T_world_obj: np.ndarray
    """(N, 4, 4) the resting poses."""
    drift_m: np.ndarray
    drift_rad: np.ndarray
    linvel: np.ndarray
    angvel: np.ndarray
    stable: np.ndarray
    """(N,) within the drift thresholds of the reference and at rest."""


def table_model(object_xml: str | Path, params: SettleParams = SettleParams()) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(object_xml))
    spec.option.timestep = params.timestep
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.worldbody.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1],
                            friction=[params.table_friction, 0.005, 0.0001], condim=4)
    for geom in spec.geoms:
        if geom.contype and geom.name != "table":
            geom.condim = 4
    return spec.compile()


class Settler:
    """Settles batches of poses of one object; the table model and per-thread data are reused."""

    def __init__(self, object_xml: str | Path, params: SettleParams = SettleParams()) -> None:
        self.params = params
        self.model = table_model(object_xml, params)
        self._data = thread_data(self.model, params.threads)

    def settle(self, T_world_obj: np.ndarray, seed: int = 0) -> Settled:
        """Drop every pose (N, 4, 4) from `drop_height` above it, with a small random spin, and
        compare where it rests."""
        m, d, p = self.model, self._data[0], self.params
        T_ref = np.asarray(T_world_obj, dtype=np.float64).reshape(-1, 4, 4)
        start = T_ref.copy()
        start[:, 2, 3] += p.drop_height
        states = np.empty((len(start), mujoco.mj_stateSize(m, STATE_SPEC)))
        spin = np.random.default_rng(seed).normal(size=(len(start), 3))
        spin *= p.nudge / np.linalg.norm(spin, axis=1, keepdims=True)
        for i, q in enumerate(poses_to_qpos(start)):
            mujoco.mj_resetData(m, d)
            d.qpos[:7] = q
            d.qvel[3:6] = spin[i]
            mujoco.mj_getState(m, d, states[i], STATE_SPEC)
        steps = int(round(p.duration / p.timestep))
        traj, _ = mujoco.rollout.rollout(m, self._data, states, nstep=steps)
        final = traj[:, -1]
        qpos, qvel = final[:, 1 : 1 + m.nq], final[:, 1 + m.nq : 1 + m.nq + m.nv]
        T_end = qpos_to_poses(qpos[:, :7])
        drift_m = np.linalg.norm(T_end[:, :3, 3] - T_ref[:, :3, 3], axis=1)
        relative = np.einsum("nji,njk->nik", T_ref[:, :3, :3], T_end[:, :3, :3])
        drift_rad = Rotation.from_matrix(relative).magnitude()
        linvel, angvel = np.linalg.norm(qvel[:, :3], axis=1), np.linalg.norm(qvel[:, 3:6], axis=1)
        stable = (drift_m < p.max_drift_m) & (drift_rad < p.max_drift_rad) & (linvel < p.max_linvel) & (angvel < p.max_angvel)
        return Settled(T_end, drift_m, drift_rad, linvel, angvel, stable)
