"""MuJoCo settling: drop the object a few millimetres onto the table and see where it rests, and
random drops for resting poses.

One model per object (the object's MJCF plus the table plane), all poses of a batch simulated in
parallel through `mujoco.rollout` on MuJoCo's threads.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import mujoco.rollout
import numpy as np
from scipy.spatial.transform import Rotation

from gomp_data.poses import from_qpos, rotation_angle, to_qpos
from gomp_data.sim.scene import add_table, object_spec
from gomp_data.success import SUCCESS
from gomp_data.sim.threads import thread_data

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
TABLE_PENETRATION = 0.003
"""How far below z = 0 a resting object's mesh may reach (m): MuJoCo's contacts sink under the
object's weight (at most 1.6 mm on the YCB references). Deeper, the mesh is in the table where
the hulls are not (trimmed hulls do not contain all of a thin wall): not a pose the object has."""


@dataclass(frozen=True)
class SettleParams:
    table_friction: float = 0.5
    drop_height: float = 0.003
    nudge: float = 0.3
    """rad/s of random spin at the drop, so an object balanced on an edge or a point (an unstable
    equilibrium that a perfect simulation would keep forever) falls over instead of passing."""
    duration: float = 2.0
    timestep: float = 0.002
    max_drift_m: float = SUCCESS.position
    max_drift_rad: float = SUCCESS.angle
    max_linvel: float = SUCCESS.linvel
    max_angvel: float = SUCCESS.angvel
    """Thresholds of the paper's success test (§5.1): a reference must pass it where it was made."""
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
    spec = object_spec(object_xml, params.timestep)
    add_table(spec, params.table_friction)
    return spec.compile()


def lowest_points(T_world_obj: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(N,) the lowest z of `vertices` (object frame) at each pose (N, 4, 4)."""
    T = np.asarray(T_world_obj, dtype=np.float64)
    return (np.einsum("nj,kj->nk", T[:, 2, :3], vertices) + T[:, 2, 3:4]).min(axis=1, initial=np.inf)


def rest_on_table(T_world_obj: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Each pose moved along z so the lowest of `vertices` (object frame) is at z = 0."""
    T = np.array(T_world_obj, dtype=np.float64)
    T[:, 2, 3] -= lowest_points(T, vertices)
    return T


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
        if not len(T_ref):  # mujoco.rollout crashes on an empty batch
            return Settled(T_ref.copy(), *(np.zeros(0) for _ in range(4)), np.zeros(0, dtype=bool))
        start = T_ref.copy()
        start[:, 2, 3] += p.drop_height
        states = np.empty((len(start), mujoco.mj_stateSize(m, STATE_SPEC)))
        spin = np.random.default_rng(seed).normal(size=(len(start), 3))
        spin *= p.nudge / np.linalg.norm(spin, axis=1, keepdims=True)
        for i, q in enumerate(to_qpos(start)):
            mujoco.mj_resetData(m, d)
            d.qpos[:7] = q
            d.qvel[3:6] = spin[i]
            mujoco.mj_getState(m, d, states[i], STATE_SPEC)
        steps = int(round(p.duration / p.timestep))
        traj, _ = mujoco.rollout.rollout(m, self._data, states, nstep=steps)
        final = traj[:, -1]
        qpos, qvel = final[:, 1 : 1 + m.nq], final[:, 1 + m.nq : 1 + m.nq + m.nv]
        T_end = from_qpos(qpos[:, :7])
        drift_m = np.linalg.norm(T_end[:, :3, 3] - T_ref[:, :3, 3], axis=1)
        drift_rad = rotation_angle(T_ref[:, :3, :3], T_end[:, :3, :3])
        linvel, angvel = np.linalg.norm(qvel[:, :3], axis=1), np.linalg.norm(qvel[:, 3:6], axis=1)
        stable = (drift_m < p.max_drift_m) & (drift_rad < p.max_drift_rad) & (linvel < p.max_linvel) & (angvel < p.max_angvel)
        return Settled(T_end, drift_m, drift_rad, linvel, angvel, stable)

    def random_drops(self, vertices: np.ndarray, count: int, rng: np.random.Generator,
                     region: tuple[tuple[float, float], tuple[float, float]]) -> np.ndarray:
        """Resting poses from `count` uniformly random orientations set on the table at uniform
        (x, y) in `region` ((x min, x max), (y min, y max)) and let fall: those that came to rest
        (the success test's speeds) with the mesh on the table (`TABLE_PENETRATION`); `vertices`
        are the mesh's, object frame."""
        T = np.tile(np.eye(4), (count, 1, 1))
        T[:, :3, :3] = Rotation.random(count, random_state=rng).as_matrix()
        T[:, 0, 3] = rng.uniform(*region[0], count)
        T[:, 1, 3] = rng.uniform(*region[1], count)
        settled = self.settle(rest_on_table(T, vertices), seed=int(rng.integers(2**31)))
        on_table = lowest_points(settled.T_world_obj, vertices) >= -TABLE_PENETRATION
        at_rest = SUCCESS.at_rest(settled.linvel, settled.angvel) & on_table
        return settled.T_world_obj[at_rest]
