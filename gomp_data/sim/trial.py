"""MuJoCo grasp trials: a free-floating Panda hand closes on the object, lifts it and shakes it.

The procedure follows ACRONYM: the object floats while the hand closes (gravity is off for that
phase, as in ACRONYM), then gravity acts while the hand lifts 10 cm and shakes along its y axis
and about it; the hand's own weight is compensated, as an arm would carry it. The fingers push with at most
70 N each, the hand's continuous grip force, so heavy objects slip. Success: at the end both
fingers still touch the object. ACRONYM's motion metrics are the object's integrated linear
and angular motion relative to the hand during closing and during shaking.

One model per object is compiled once; all trials of a batch run as open-loop controls
(finger targets, mocap pose of the hand) through `mujoco.rollout` on MuJoCo's own threads, in
two calls: closing without gravity, then the rest from the closed states.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import mujoco.rollout
import numpy as np
from scipy.spatial.transform import Rotation

from gomp_data import gripper
from gomp_data.poses import quaternion_angle, to_qpos
from gomp_data.sim.scene import FINGER_JOINTS, STIFF_SOLREF, add_hand, collision_geoms, object_spec
from gomp_data.sim.threads import thread_data

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_MOCAP_QUAT
CHUNK = 256
"""Trials per rollout call: bounds the memory of the state trajectories (about 30 MB)."""


@dataclass(frozen=True)
class TrialParams:
    friction: float = 0.5
    """Object–finger sliding friction: the middle of the paper's randomisation range."""
    grip_force: float = gripper.GRIP_FORCE
    timestep: float = 0.002
    close_time: float = 0.3
    lift_time: float = 0.4
    lift_height: float = 0.10
    shake_time: float = 0.4
    """One full cycle at shake_frequency."""
    shake_frequency: float = 2.5
    shake_amplitude: float = 0.015
    """m along the gripper y axis."""
    shake_angle: float = 0.2
    """rad about the gripper y axis."""
    hold_time: float = 0.1
    solver_iterations: int = 20
    """Newton iterations per step: MuJoCo's 100 gave the same success rate on 400 pitcher trials, 20% slower."""
    threads: int = 0
    """MuJoCo threads; 0: see `gomp_data.sim.threads.thread_data`."""

    @property
    def duration(self) -> float:
        return self.close_time + self.lift_time + self.shake_time + self.hold_time


@dataclass
class TrialResults:
    success: np.ndarray
    """(N,) both fingers touch the object at the end."""
    closing_linear: np.ndarray
    closing_angular: np.ndarray
    shaking_linear: np.ndarray
    shaking_angular: np.ndarray
    """(N,) integrated motion of the object relative to the hand (m, rad), as ACRONYM records."""
    final_opening: np.ndarray
    """(N,) distance between the finger inner faces at the end (m)."""


def build_model(object_xml: str | Path, params: TrialParams = TrialParams()) -> mujoco.MjModel:
    """Object (its hulls, mass and inertia from `assets`) plus the hand, compiled once."""
    spec = object_spec(object_xml, params.timestep)
    spec.option.iterations = params.solver_iterations
    spec.option.ls_iterations = max(params.solver_iterations // 2, 4)
    for geom in collision_geoms(spec):
        geom.friction = [params.friction, 0.005, 0.0001]
        geom.condim = 4
        geom.solref = list(STIFF_SOLREF)
    add_hand(spec, params.friction, params.grip_force)
    return spec.compile()


class GraspTrial:
    """Runs batches of grasp trials on one object; the model and per-thread data are reused."""

    def __init__(self, object_xml: str | Path, params: TrialParams = TrialParams()) -> None:
        self.params = params
        self.model = build_model(object_xml, params)
        self._data = thread_data(self.model, params.threads)
        m = self.model
        self._object_body = 1
        self._object_geoms = {g for g in range(m.ngeom) if m.geom_bodyid[g] == self._object_body and m.geom_contype[g]}
        self._finger_geoms = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{n}_pad") for n in FINGER_JOINTS]
        self._finger_qpos = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in FINGER_JOINTS]
        self._hand_qpos = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "hand_free")]
        self._object_qpos = m.jnt_qposadr[m.body_jntadr[self._object_body]]

    @property
    def steps(self) -> int:
        return int(round(self.params.duration / self.params.timestep))

    def _phase_steps(self) -> tuple[int, int, int]:
        dt = self.params.timestep
        close = int(round(self.params.close_time / dt))
        lift = close + int(round(self.params.lift_time / dt))
        shake = lift + int(round(self.params.shake_time / dt))
        return close, lift, shake

    def _initial_states(self, T_world_obj: np.ndarray, T_world_grasp: np.ndarray) -> np.ndarray:
        """Object and hand at their world poses, fingers open."""
        m, d = self.model, self._data[0]
        states = np.empty((len(T_world_obj), mujoco.mj_stateSize(m, STATE_SPEC)))
        for i, (qo, qg) in enumerate(zip(to_qpos(T_world_obj), to_qpos(T_world_grasp))):
            mujoco.mj_resetData(m, d)
            d.qpos[self._object_qpos : self._object_qpos + 7] = qo
            d.qpos[self._hand_qpos : self._hand_qpos + 7] = qg
            mujoco.mj_getState(m, d, states[i], STATE_SPEC)
        return states

    def _controls(self, T_world_grasp: np.ndarray) -> np.ndarray:
        """(N, steps, ncontrol): finger targets and the hand's mocap path."""
        p = self.params
        n, steps = len(T_world_grasp), self.steps
        close, lift, shake = self._phase_steps()
        t = np.arange(steps) * p.timestep
        rise = np.clip((np.arange(steps) - close) / max(lift - close, 1), 0.0, 1.0)
        height = p.lift_height * (3 * rise**2 - 2 * rise**3)  # smooth start and stop
        in_shake = (np.arange(steps) >= lift) & (np.arange(steps) < shake)
        phase = 2 * np.pi * p.shake_frequency * (t - lift * p.timestep)
        wobble = np.where(in_shake, np.sin(phase), 0.0)

        y_axis = T_world_grasp[:, :3, 1]
        pos = T_world_grasp[:, None, :3, 3] + height[None, :, None] * np.array([0, 0, 1.0])
        pos = pos + p.shake_amplitude * wobble[None, :, None] * y_axis[:, None, :]
        base = Rotation.from_matrix(T_world_grasp[:, :3, :3])
        quat = np.empty((n, steps, 4))
        for i in range(n):  # rotation about the gripper's own y axis
            rot = base[i] * Rotation.from_rotvec(np.outer(p.shake_angle * wobble, [0, 1.0, 0]))
            quat[i] = rot.as_quat(scalar_first=True)

        nu = self.model.nu
        # Finger targets sweep from open to closed over most of the closing phase (about 0.18 m/s,
        # the order of the Panda's finger speed), so the pads meet the object gently; once it
        # blocks them the force saturates at the grip force.
        sweep = np.clip(np.arange(steps) / max(int(0.75 * close), 1), 0.0, 1.0)
        ctrl = np.broadcast_to((-gripper.MAX_OPENING / 2 * sweep)[None, :, None], (n, steps, nu))
        # mj_setState order follows the mjtState bits: ctrl, mocap_pos, mocap_quat.
        return np.concatenate([ctrl, pos, quat], axis=2)

    def run(self, T_obj_grasp: np.ndarray, T_world_obj: np.ndarray | None = None) -> TrialResults:
        """Simulate every grasp (N, 4, 4) given in the object frame, with the object at
        `T_world_obj` (N, 4, 4; default: its own frame), gravity along world −z."""
        T = np.asarray(T_obj_grasp, dtype=np.float64).reshape(-1, 4, 4)
        W = np.tile(np.eye(4), (len(T), 1, 1)) if T_world_obj is None else np.asarray(T_world_obj, dtype=np.float64).reshape(-1, 4, 4)
        parts = [self._evaluate(self._simulate(W[i : i + CHUNK], W[i : i + CHUNK] @ T[i : i + CHUNK])) for i in range(0, len(T), CHUNK)]
        if not parts:
            return TrialResults(np.zeros(0, dtype=bool), *(np.zeros(0) for _ in range(5)))
        return TrialResults(*(np.concatenate(f) for f in zip(*(vars(p).values() for p in parts))))

    def _simulate(self, T_world_obj: np.ndarray, T_world_grasp: np.ndarray) -> np.ndarray:
        """(N, steps, nstate) trajectories: closing without gravity, then lift and shake with it."""
        close = self._phase_steps()[0]
        controls = self._controls(T_world_grasp)
        initial = self._initial_states(T_world_obj, T_world_grasp)
        gravity = self.model.opt.gravity.copy()
        self.model.opt.gravity[:] = 0.0
        try:
            closing, _ = mujoco.rollout.rollout(self.model, self._data, initial, controls[:, :close], control_spec=CONTROL_SPEC)
        finally:
            self.model.opt.gravity[:] = gravity
        rest, _ = mujoco.rollout.rollout(self.model, self._data, closing[:, -1], controls[:, close:], control_spec=CONTROL_SPEC)
        return np.concatenate([closing, rest], axis=1)

    def _evaluate(self, traj: np.ndarray) -> TrialResults:
        m, d = self.model, self._data[0]
        qpos = traj[:, :, 1 : 1 + m.nq]  # FULLPHYSICS: time, qpos, qvel, ...
        rel_pos, rel_quat = _relative_pose(qpos, self._hand_qpos, self._object_qpos)
        close, _, shake = self._phase_steps()
        lin = np.linalg.norm(np.diff(rel_pos, axis=1), axis=2)
        ang = quaternion_angle(rel_quat[:, :-1], rel_quat[:, 1:])
        success = np.empty(len(traj), dtype=bool)
        opening = np.empty(len(traj))
        for i in range(len(traj)):
            mujoco.mj_setState(m, d, traj[i, -1], STATE_SPEC)
            mujoco.mj_forward(m, d)
            success[i] = self._held(d)
            opening[i] = gripper.MAX_OPENING + d.qpos[self._finger_qpos[0]] + d.qpos[self._finger_qpos[1]]
        return TrialResults(
            success=success,
            closing_linear=lin[:, :close].sum(axis=1),
            closing_angular=ang[:, :close].sum(axis=1),
            shaking_linear=lin[:, close:shake].sum(axis=1),
            shaking_angular=ang[:, close:shake].sum(axis=1),
            final_opening=opening,
        )

    def _held(self, d: mujoco.MjData) -> bool:
        touching = set()
        for c in d.contact[: d.ncon]:
            pair = {int(c.geom1), int(c.geom2)}
            for k, finger in enumerate(self._finger_geoms):
                if finger in pair and pair & self._object_geoms:
                    touching.add(k)
        return len(touching) == 2


def _relative_pose(qpos: np.ndarray, hand: int, obj: int) -> tuple[np.ndarray, np.ndarray]:
    """Object position (N, S, 3) and orientation quaternion (N, S, 4) in the hand frame."""
    n, s = qpos.shape[:2]
    hand_rot = Rotation.from_quat(qpos[:, :, hand + 3 : hand + 7].reshape(-1, 4), scalar_first=True)
    obj_rot = Rotation.from_quat(qpos[:, :, obj + 3 : obj + 7].reshape(-1, 4), scalar_first=True)
    delta = (qpos[:, :, obj : obj + 3] - qpos[:, :, hand : hand + 3]).reshape(-1, 3)
    rel_pos = hand_rot.inv().apply(delta).reshape(n, s, 3)
    rel_quat = (hand_rot.inv() * obj_rot).as_quat().reshape(n, s, 4)
    return rel_pos, rel_quat
