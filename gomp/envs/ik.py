"""Damped-least-squares differential IK: relative end-effector commands to joint targets, for
a batch of arms at once.

The policy acts in the end-effector's space (paper, appendix: 6D relative commands); the arm is
driven by joint position servos. Each command moves a target pose, and one DLS step on MuJoCo's
site Jacobian maps the error from the current pose to that target into a joint displacement,
Δq = Jᵀ(JJᵀ + λ²I)⁻¹[Δp; Δθ]. Steering towards a kept target rather than stepping from the
current pose stops the linearisation error and the servo lag of each period from adding up
(relative steps alone drift about 10% of the distance travelled); of the part of the target
not reached, at most a centimetre is carried into the next period, so that a hand blocked by
the object or the table does not wind the target up. Batched over environments (numpy, one
Jacobian call per arm) because per-arm Python cost a fifth of an environment step.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from gomp.envs.robot import JOINTS, Q_MAX, Q_MIN, TCP_SITE

DAMPING = 0.05
"""λ of the damped least squares (m): the command error accepted near singularities."""
CARRY = (0.01, 0.05)
"""How much of the unreached target (m, rad) is carried into the next period."""


class DiffIK:
    """Joint targets for `count` arms whose models share one layout (the same site and joints)."""

    def __init__(self, model: mujoco.MjModel, count: int = 1, damping: float = DAMPING,
                 box: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None) -> None:
        self.site = model.site(TCP_SITE).id
        self.box = None if box is None else np.asarray(box, dtype=np.float64)
        """(low, high) corners (m, world) the target position is kept within; None: anywhere."""
        joints = [model.joint(name) for name in JOINTS]
        self.qpos = np.array([j.qposadr[0] for j in joints])
        self.dofs = np.array([j.dofadr[0] for j in joints])
        self.damping = damping
        self._jacp = np.zeros((count, 3, model.nv))
        self._jacr = np.zeros((count, 3, model.nv))
        self.position = np.zeros((count, 3))
        self.rotation = Rotation.identity(count)
        """The target poses."""

    def reset(self, data: mujoco.MjData, index: int = 0) -> None:
        """Arm `index` targets its hand's current pose (at an episode's start); `data` forward-computed."""
        self.position[index] = data.site_xpos[self.site]
        rotations = self.rotation.as_quat()
        rotations[index] = Rotation.from_matrix(data.site_xmat[self.site].reshape(3, 3)).as_quat()
        self.rotation = Rotation.from_quat(rotations)

    def targets(self, models: Sequence[mujoco.MjModel], datas: Sequence[mujoco.MjData], dpos: np.ndarray,
                drot: np.ndarray) -> np.ndarray:
        """(count, 7) joint targets after moving each target by `dpos` (count, 3; m, world frame)
        and turning it by the rotation vectors `drot` (count, 3; rad, world frame), within the
        joint limits; every `data` forward-computed."""
        position = np.stack([d.site_xpos[self.site] for d in datas])
        rotation = Rotation.from_matrix(np.stack([d.site_xmat[self.site] for d in datas]).reshape(-1, 3, 3))
        self.position = _within(self.position, position, CARRY[0]) + dpos
        if self.box is not None:
            self.position = np.clip(self.position, *self.box)
        left = _within((self.rotation * rotation.inv()).as_rotvec(), np.zeros(3), CARRY[1])
        self.rotation = Rotation.from_rotvec(drot) * Rotation.from_rotvec(left) * rotation
        error = np.concatenate([self.position - position, (self.rotation * rotation.inv()).as_rotvec()], axis=1)
        q = np.stack([d.qpos[self.qpos] for d in datas])
        return np.clip(q + self.step(models, datas, error), Q_MIN, Q_MAX)

    def step(self, models: Sequence[mujoco.MjModel], datas: Sequence[mujoco.MjData], error: np.ndarray) -> np.ndarray:
        """(count, 7) DLS joint displacements for pose errors [Δp; Δθ] (count, 6) at the current states."""
        for i, (model, data) in enumerate(zip(models, datas)):
            mujoco.mj_jacSite(model, data, self._jacp[i], self._jacr[i], self.site)
        jac = np.concatenate([self._jacp[:, :, self.dofs], self._jacr[:, :, self.dofs]], axis=1)  # (count, 6, 7)
        damped = jac @ jac.transpose(0, 2, 1) + self.damping**2 * np.eye(6)
        return (jac.transpose(0, 2, 1) @ np.linalg.solve(damped, error[..., None]))[..., 0]

    def solve(self, model: mujoco.MjModel, data: mujoco.MjData, position: np.ndarray, rotation: Rotation,
              iterations: int = 200) -> np.ndarray:
        """Joint positions that put one arm's TCP at a pose, iterating DLS steps on the kinematics
        from `data`'s joint positions (a start pose; arm 0's Jacobian buffers are used)."""
        q = data.qpos[self.qpos].copy()
        for _ in range(iterations):
            data.qpos[self.qpos] = q
            mujoco.mj_forward(model, data)
            now = Rotation.from_matrix(data.site_xmat[self.site].reshape(3, 3))
            error = np.concatenate([position - data.site_xpos[self.site], (rotation * now.inv()).as_rotvec()])
            if np.linalg.norm(error) < 1e-6:
                break
            q = np.clip(q + self.step([model], [data], error[None])[0], Q_MIN, Q_MAX)
        return q


def _within(points: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """Each point (…, 3) pulled back onto the ball of `radius` about its centre if it lies outside."""
    offset = points - centres
    norm = np.linalg.norm(offset, axis=-1, keepdims=True)
    return centres + offset * np.minimum(1.0, radius / np.maximum(norm, 1e-12))
