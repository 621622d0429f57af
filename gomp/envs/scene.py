"""One object's manipulation scene: its MJCF (hulls scaled), the table and the Franka arm,
compiled once per object and scale; the per-episode physical parameters set on a copy.

Scale changes the collision meshes, so each scale is its own compiled model (prebuilt variants);
friction and density only change numbers, so each episode takes a copy of its scale's model and
writes them in. All variants of one object have the same sizes, so one MjData serves them all.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from gomp.envs import occlusion, robot
from gomp_data.sim import TABLE, SimObject, add_table, object_spec


@dataclass(frozen=True)
class Physics:
    """An episode's randomised physical parameters (paper, appendix: domain randomisation)."""

    object_friction: float
    table_friction: float
    density: float
    """kg/m³: the object's mass is density × its mesh volume × scale³."""
    scale: float


class ArmScene:
    """The compiled variants of one object's scene and where its state lives in them."""

    def __init__(self, obj: SimObject, scales: tuple[float, ...], timestep: float, robot_file: str | None = None,
                 robot_site: str = robot.TCP_SITE) -> None:
        self.obj = obj
        self.robot = robot_file, robot_site
        """A user's Panda MJCF and its end-effector site (`robot.add_robot_file`); None: the project's arm."""
        self.volume = float(obj.mesh.volume)
        self.models = {scale: self._compile(scale, timestep) for scale in scales}
        model = self.models[scales[0]]
        self.body = model.body(obj.object_id).id
        joint = model.body_jntadr[self.body]
        self.qpos, self.dof = int(model.jnt_qposadr[joint]), int(model.jnt_dofadr[joint])
        self.arm_qpos = np.array([model.joint(name).qposadr[0] for name in robot.JOINTS])
        self.arm_dof = np.array([model.joint(name).dofadr[0] for name in robot.JOINTS])
        self.arm_ctrl = np.array([model.actuator(name).id for name in robot.JOINTS])
        self.object_geoms = np.flatnonzero((model.geom_bodyid == self.body) & (model.geom_contype > 0))
        self.table_geom = model.geom(TABLE).id
        self.arm_geoms = occlusion.arm_geoms(model, self.body)
        """The arm's geoms a camera sees: what hides the object from the student's cameras."""

    def _compile(self, scale: float, timestep: float) -> mujoco.MjModel:
        spec = object_spec(self.obj.xml, timestep)
        for mesh in spec.meshes:
            mesh.scale = [scale] * 3
        add_table(spec, friction=0.5)
        robot_file, site = self.robot
        if robot_file:
            robot.add_robot_file(spec, robot_file, site)
        else:
            robot.add_panda(spec)
        return spec.compile()

    def model(self, physics: Physics) -> mujoco.MjModel:
        """A copy of the scale's model with this episode's friction and mass."""
        model = copy.copy(self.models[physics.scale])
        model.geom_friction[self.object_geoms, 0] = physics.object_friction
        model.geom_friction[self.table_geom, 0] = physics.table_friction
        base = self.models[physics.scale]
        mass = physics.density * self.volume * physics.scale**3
        model.body_mass[self.body] = mass
        model.body_inertia[self.body] = base.body_inertia[self.body] * (mass / base.body_mass[self.body]) * physics.scale**2
        return model

    def place(self, model: mujoco.MjModel, data: mujoco.MjData, T_world_obj: np.ndarray, q: np.ndarray) -> None:
        """Object at rest at `T_world_obj`, arm still at joint positions `q` with its servos there.
        Recomputes the model's mass-derived constants first (`mj_setConst`): the constraint
        solver scales its softness by the inverse weights of the compiled masses, and a lighter
        object left with a heavier one's blew up within a few steps in 6% of episodes."""
        mujoco.mj_setConst(model, data)
        mujoco.mj_resetData(model, data)
        data.qpos[self.qpos:self.qpos + 3] = T_world_obj[:3, 3]
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T_world_obj[:3, :3]).ravel())
        data.qpos[self.qpos + 3:self.qpos + 7] = quat
        data.qpos[self.arm_qpos] = q
        data.ctrl[self.arm_ctrl] = q
        mujoco.mj_forward(model, data)
