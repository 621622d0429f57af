"""`GompEnv`: the teacher's manipulation task as rsl_rl's `VecEnv` (paper §4.3–4.4, appendix).

N environments, each an object of the graspable sets on the table with the Franka arm above it,
starting from a resting pose where no top-down grasp works. Actions are 6D relative end-effector
commands in [−1, 1] (Δposition, Δrotation vector, world frame) scaled by `action_scale`, mapped
to joint targets by differential IK, held for one 0.1 s control period. The reward is the
graspability field's (`gomp.field`): w_r·r_reach (the hand's distance to the object) +
w_m·r_manip (the object's distance to its references), plus CORN's bonus on success. An episode
ends at success (within the tolerances of any reference and at rest below the curriculum's
speeds), when the object leaves the workspace, or at `episode_steps`; the last two are flagged
as time-outs, so that PPO bootstraps them. Leaving unbootstrapped let a policy escape the
shaping's per-step cost by pushing objects off (a first run, BENCHMARKS.md issue 18); a penalty
instead (both potentials to 0, −0.3) taught the next run to keep the hand away from objects. A step in which
the simulation blew up (MuJoCo reset it, or the object is far away or fast) ends its episode as
a time-out with no reward, so that it is neither a success nor a fall.

Each environment owns its MjModel (a copy with the episode's friction and mass) and MjData;
physics steps across threads (MuJoCo releases the GIL), everything else is batched torch.
"""

from __future__ import annotations

import os
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np
import torch
from scipy.spatial.transform import Rotation
from tensordict import TensorDict
from rsl_rl.env import VecEnv

from gomp.envs.ik import DiffIK
from gomp.envs.initial import InitialParams, cached, near_a_reference, outside, within_rise
from gomp.envs.robot import JOINTS, QDOT_MAX, READY_Q, TCP_SITE
from gomp.envs.scene import ArmScene, Physics
from gomp.field import (LAMBDA, SUCCESS_BONUS, TAU, W_MANIP, W_REACH, GraspabilityField, is_success, reaching_reward,
                        total_reward)
from gomp.envs.observations import WORKSPACE
from gomp.envs.observer import PartialClouds, surface_sample
from gomp.envs.occlusion import ArmShapes
from gomp.field.states import TURN, perturbed_references
from gomp.field.symmetry import cached_symmetries, symmetric_references
from gomp_data import shards
from gomp_data.files import default_cache_dir
from gomp_data.gripper import TCP_Z
from gomp_data.poses import from_qpos, rotation_6d, rotation_angle
from gomp_data.sim import RegraspParams, SimObject
from gomp_data.success import SUCCESS

EPISODES_KEPT = 10_000
FAR, FAST = 5.0, 20.0
"""An object more than 5 m from the origin or faster than 20 m/s has blown up without MuJoCo
noticing (its check is at 1e10): the step counts as unstable."""
PERTURBED_DRAWS = 64
"""Perturbed references drawn for a start, the first outside the success tolerances kept (at
`perturbation` 0.2, about 1 draw in 11 is: turned more than 15°)."""
STARTS = ("non-graspable", "perturbed", "mixed")
"""`EnvConfig.starts`'s choices."""
OBJECTIVES = ("graspability", "goal", "nearest")
"""`EnvConfig.objective`'s choices."""
HOME = np.array([0.5, 0.0, 0.4])
"""The gripper home (DESIGN.md): the hand's base frame there, approaching straight down."""
HOME_ROTATION = Rotation.from_euler("x", np.pi)
"""Approaching straight down: the gripper frame turned half a turn about world x."""


PAPER_TIMESTEP = 1 / 80
"""The paper's physics step (s), 8 per control period: the environment's until check Z3."""


@dataclass(frozen=True)
class EnvConfig:
    timestep: float = 1 / 160
    """Physics step (s): 16 per control period, half the paper's 1/80 s. At 1/80 s the servos of
    joints 1 and 3 chatter whenever the shoulder is near straight (joint 2 near 0, the two axes
    in line, as with the hand low near the base): once the pair counter-rotates by 1 rad/s, their
    torques saturate and flip sign every step, at about 4 rad/s, past Franka's speed limits, and
    the hand stops following its commands. The hand-coded pusher's arm chattered in 67% of its
    env-steps at 1/80 s and 0.3% at 1/160 s, and its success rose from 26% to 62%
    (`tests/test_arm.py`; `benchmarks/scripted_push.py`'s `overspeed`; BENCHMARKS.md issue 18,
    check Z3). Under random actions MuJoCo ran 4,800 env-steps without a reset at 1/80 s as at
    1/100–1/400 s (`benchmarks/arm_physics.py`)."""
    control_period: float = 0.1
    hand_box: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    """(low, high) corners (m, world) the hand's commanded position is kept within, as a real
    arm's workspace limits keep it over the table; None: anywhere the arm reaches. Exploration
    without one carried the hand 0.6–0.85 m from the object by an episode's end (BENCHMARKS.md,
    issue 18, check W)."""
    episode_steps: int = 300
    action_scale: tuple[float, float] = (0.06, 0.1)
    """m and rad per unit action; the action-scale stage sets (0.02, 0.03)."""
    rest_speeds: tuple[float, float] = (0.3, 1.2)
    """Linear and angular speed (m/s, rad/s) below which a near pose counts as at rest; the
    velocity curriculum lowers them to the paper's (0.01, 0.1)."""
    object_friction: tuple[float, float] = (0.3, 0.7)
    table_friction: tuple[float, float] = (0.3, 0.8)
    density: tuple[float, float] = (500.0, 1500.0)
    scales: tuple[float, ...] = (0.8, 0.9, 1.0, 1.1, 1.2)
    initial: InitialParams = field(default_factory=InitialParams)
    max_rise: float | None = None
    """Keep only the non-graspable starts from which some reference's centre of mass is at most
    this much higher (m; `initial.least_rise`): pushes and topples can reach those, while lifting
    a flat object onto a higher face needs more friction than the contacts have (a book lying
    flat). None keeps every non-graspable start, the task as drawn."""
    approach: str = "any"
    """Which top-down grasp a non-graspable start defeats (`initial`): "any", a gripper free to
    move to the object (every start must be turned onto another face), or "fixed", the gripper
    at its fixed approach pose, the paper's (a start may lie on a graspable face, pushed or
    turned away from where that gripper grasps)."""
    drop_region: float | None = None
    """Half-width (m) of the square about the point under the gripper home where the non-graspable
    starts are dropped (`InitialParams.region`); None: the field's whole workspace, ±15 cm."""
    symmetric: bool = False
    """Close each object's references under its rotational symmetries (`gomp.field.symmetry`):
    a cup turned about its own axis is the same state, so the field and the success test count it
    as near the reference it was turned from. False: the references as built (the paper's test)."""
    objective: str = "graspability"
    """What the manipulation term and the success test measure against: "graspability", the set
    (GOMP: the soft minimum over the references with the anchor, success at any); "goal", the
    goal-conditioned pose-reaching baseline (CORN, DyWA): one reference drawn at each reset (or
    `goal_index`) is the target, the potential is on D to it alone and success is at it alone;
    "nearest", the nearest-reference oracle: the target at every step is the reference nearest
    the object now (D's hard minimum, no anchor), success at any. For "goal" and "nearest" the
    actor also reads the target's pose (observation group `goal`)."""
    goal_index: int | None = None
    """With objective "goal", the reference every episode targets (an evaluation against each
    reference in turn: the multi-reference oracle); None draws one at each reset."""
    references: int | None = None
    """Use each object's first G references by the build's selection order (the reference-count
    ablation) in the field and the success test; None: all of them. The starts are chosen against
    all of them, so that every G starts from the same poses."""
    tau: float = TAU
    """The soft minimum's temperature (m) for objective "graspability"; 0 is the hard minimum."""
    lam: float = LAMBDA
    """The anchor's weight for objective "graspability"; 0 drops the anchor term."""
    success_bonus: float = SUCCESS_BONUS
    reach_to: str = "centre"
    """What the reach term measures the hand's distance to: the object's "centre" (its frame's
    origin; the paper's "distance to the object") or its "surface" (the nearest point of its
    cloud). Towards the centre, a hand that has arrived keeps being drawn down into the object:
    a third of the near-push episodes tipped it (BENCHMARKS.md, issue 18)."""
    reward_weights: tuple[float, float] = (W_REACH, W_MANIP)
    """w_r and w_m (the paper's 0.2 and 1.0); a diagnostic run may weigh one term alone."""
    starts: str = "non-graspable"
    """Where episodes start: "non-graspable", the task (cached resting poses where no top-down
    grasp works); "perturbed", a pushing task for checking that a policy learns at all: a
    reference shifted up to 8 cm on the table and turned up to 90° about the vertical
    (`gomp.field.states.perturbed_references`), outside the success tolerances; or "mixed",
    each episode either, with even odds: the task, with the near starts where the shaping and
    the success bonus are found early (a start curriculum)."""
    perturbation: float = 1.0
    """How far a perturbed start may be from its reference, as a share of the largest shift
    (8 cm) and turn (90°): below 1, a start curriculum of nearer pushes; above the success
    tolerance's share of the turn (15° of 90°), or no start would be outside it."""
    end_at_success: bool = True
    """End an episode when the object reaches a reference at rest (training, the teacher's
    evaluation). The closed loop turns it off: there the student's own stopping rule ends it."""
    partial_cloud: bool = False
    """Add the student's observation group `partial`: the three cameras' fused partial cloud of
    the object, 512 points with depth noise (`observer.PartialClouds`)."""
    arm_occlusion: bool = True
    """With `partial_cloud`, the arm hides what is behind it from the cameras (`occlusion`), as
    the paper's cameras see the arm; False: the cameras see the object unobstructed."""
    robot: str | None = None
    """A Panda MJCF file in place of the project's arm (MuJoCo Menagerie's, say): `robot.add_robot_file`."""
    robot_site: str = TCP_SITE
    """The robot file's end-effector site: the gripper frame at the grasp centre."""
    threads: int = 0
    """Physics threads; 0: one per core."""


class GompEnv(VecEnv):
    """The teacher's environment on a build's objects (`objects`: ids, default all)."""

    def __init__(self, graspsets, num_envs: int, objects: list[str] | None = None, seed: int = 0,
                 device: str = "cpu", **config) -> None:
        self.cfg = EnvConfig(**config)
        if self.cfg.reach_to not in ("centre", "surface"):
            raise ValueError(f"reach_to={self.cfg.reach_to!r}: choose centre or surface")
        if self.cfg.starts not in STARTS:
            raise ValueError(f"starts={self.cfg.starts!r}: choose one of {', '.join(STARTS)}")
        if self.cfg.objective not in OBJECTIVES:
            raise ValueError(f"objective={self.cfg.objective!r}: choose one of {', '.join(OBJECTIVES)}")
        if self.cfg.references is not None and self.cfg.references < 1:
            raise ValueError(f"references={self.cfg.references}: choose at least 1")
        if not SUCCESS.angle / TURN < self.cfg.perturbation <= 1.0:
            raise ValueError(f"perturbation={self.cfg.perturbation}: choose one in ({SUCCESS.angle / TURN:.3f}, 1]")
        self.num_envs, self.num_actions, self.device = num_envs, 6, torch.device(device)
        self.max_episode_length = self.cfg.episode_steps
        sets = graspsets if isinstance(graspsets, shards.GraspSets) else shards.open(str(graspsets))
        regrasp = RegraspParams.from_build(sets.manifest["build"])
        candidates = [_Object(sets, object_id, self.cfg, regrasp) for object_id in (objects or sets.object_ids)]
        self.objects = [o for o in candidates if len(o.initial.T_world_obj) or self.cfg.starts == "perturbed"]
        self.left_out = {o.object_id: self._why_left_out(o.initial.resting) for o in candidates if o not in self.objects}
        """Objects with nothing to start from (graspable however they land), with the reason; pushes
        of the references (`starts` "perturbed") start from every object."""
        if not self.objects:
            raise ValueError(f"no object to train on: {self.left_out}")
        layouts = {(o.scene.qpos, o.scene.dof, *o.scene.arm_qpos, *o.scene.arm_dof) for o in self.objects}
        assert len(layouts) == 1, "every scene lays out the object's free joint first, then the arm"
        assert len({len(o.scene.arm_geoms) for o in self.objects}) == 1, "every scene has the same arm"
        self.slot = [self.objects[i % len(self.objects)] for i in range(num_envs)]
        self.rng = np.random.default_rng(seed)
        self.tcp_site = self.objects[0].scene.models[self.cfg.scales[0]].site(TCP_SITE).id
        self.substeps = round(self.cfg.control_period / self.cfg.timestep)
        self.models: list[mujoco.MjModel] = [o.scene.models[self.cfg.scales[0]] for o in self.slot]
        self.data = [mujoco.MjData(m) for m in self.models]
        self.ik = DiffIK(self.models[0], count=num_envs, box=self.cfg.hand_box)
        self.home_q = home_configuration(self.models[0])
        self.pool = ThreadPoolExecutor(self.cfg.threads or os.cpu_count())
        G = max(len(o.refs) * len(o.symmetries) for o in self.objects)
        tau, lam = (self.cfg.tau, self.cfg.lam) if self.cfg.objective == "graspability" else (0.0, 0.0)
        self.field = GraspabilityField(torch.zeros(num_envs, G, 4, 4, dtype=torch.float64),
                                       torch.zeros(num_envs, len(self.objects[0].keypoints), 3, dtype=torch.float64),
                                       torch.ones(num_envs, dtype=torch.float64), torch.zeros(num_envs, G, dtype=torch.bool),
                                       tau=tau, lam=lam)
        self.goal = np.full(num_envs, -1)
        """Each episode's target reference with objective "goal" (an index into the object's
        references as built; −1 otherwise)."""
        self.points = np.zeros((num_envs, self.objects[0].points.shape[0], 3))
        self.ref_grasps = torch.eye(4, dtype=torch.float64).repeat(num_envs, G, 1, 1)
        """Each reference's grasp in the object frame, at the episode's scale [N, G, 4, 4]."""
        self.physics: list[Physics | None] = [None] * num_envs
        self.observer = PartialClouds(num_envs, seed=seed) if self.cfg.partial_cloud else None
        self.arm = (ArmShapes(self.models[0], [o.scene.arm_geoms for o in self.slot])
                    if self.cfg.partial_cloud and self.cfg.arm_occlusion else None)
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self.rest_speeds, self.action_scale = self.cfg.rest_speeds, self.cfg.action_scale
        """The curriculum's current stage (`set_stage`)."""
        self.returns = torch.zeros(num_envs, dtype=torch.float64)
        self.episodes: deque[dict] = deque(maxlen=EPISODES_KEPT)
        """Finished episodes since the caller last emptied it (the newest EPISODES_KEPT):
        environment, object, kind of start, success, off the table, unstable, return, steps, final d̄, how far
        the object moved and turned from its start, the hand's final distance to it, and the
        final object and TCP poses."""
        self.start = np.tile(np.eye(4), (num_envs, 1, 1))
        """Each episode's initial object pose."""
        self.start_kind = ["non-graspable"] * num_envs
        """Each episode's kind of start: "non-graspable" (the task) or "perturbed"."""
        self.previous_action = np.zeros((num_envs, 6))
        self.reach = torch.zeros(num_envs, dtype=torch.float64)
        self._reset(np.arange(num_envs))

    def _why_left_out(self, resting: int) -> str:
        """Why an object has no start: what none of its resting poses is."""
        rise = "" if self.cfg.max_rise is None else f" with a reference at most {self.cfg.max_rise} m higher"
        outside = "outside the success tolerances of every reference"
        if self.cfg.approach == "fixed":
            return f"none of its {resting} resting poses is {outside}{rise}"
        return f"none of its {resting} resting poses is non-graspable{rise} and {outside}"

    # -- the VecEnv contract -------------------------------------------------------------------

    def get_observations(self) -> TensorDict:
        """Groups: `policy`, the teacher's state (joint positions and velocities, TCP position and
        6D rotation, previous action, object position, 6D rotation, linear and angular velocity);
        `cloud`, the object's full point cloud (N, 512, 3), world frame; `privileged`, for the
        critic only: d̃, d̄ and the nearest reference's position and 6D rotation; `goal`, that
        reference's pose alone (the target of the objectives "goal" and "nearest", which their
        actors read); for the
        student, `proprio` (joint positions, TCP position and 6D rotation, previous action),
        `graspability` (its targets: d̄, and the nearest reference's grasp moved with the
        object, position and 6D rotation) and, with `partial_cloud`, `partial`, the cameras'
        partial cloud (N, 512, 3)."""
        return self._observations(self.state())

    def _observations(self, state: dict[str, np.ndarray]) -> TensorDict:
        proprio = np.concatenate([state["q"], state["tcp"], rotation_6d(state["T_tcp"]), self.previous_action], axis=1)
        policy = np.concatenate([state["q"], state["qvel"], state["tcp"], rotation_6d(state["T_tcp"]), self.previous_action,
                                 state["T_obj"][:, :3, 3], rotation_6d(state["T_obj"]), state["linvel"], state["angvel"]], axis=1)
        envs = torch.arange(self.num_envs)
        nearest = self.field.refs[envs, self.field.anchor].numpy()  # the field's i*, now
        dbar = (self.field.previous / self.field.diagonal).numpy()[:, None]
        privileged = np.concatenate([self.field.previous.numpy()[:, None], dbar, nearest[:, :3, 3], rotation_6d(nearest)], axis=1)
        grasp = state["T_obj"] @ self.ref_grasps[envs, self.field.anchor].numpy()  # i*'s grasp moved with the object
        groups = {"policy": policy, "proprio": proprio, "cloud": self._cloud(state["T_obj"]), "privileged": privileged,
                  "goal": np.concatenate([nearest[:, :3, 3], rotation_6d(nearest)], axis=1),
                  "graspability": np.concatenate([dbar, grasp[:, :3, 3], rotation_6d(grasp)], axis=1)}
        if self.observer is not None:
            groups["partial"] = self.observer(state["T_obj"], None if self.arm is None else self.arm.pose(self.data))[0]
        return TensorDict({k: torch.as_tensor(v, dtype=torch.float32, device=self.device) for k, v in groups.items()},
                          batch_size=[self.num_envs], device=self.device)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        action = actions.detach().to("cpu", torch.float64).clamp(-1, 1).numpy()
        dpos, drot = action[:, :3] * self.action_scale[0], action[:, 3:] * self.action_scale[1]
        targets = self.ik.targets(self.models, self.data, dpos, drot)
        unstable = torch.tensor(list(self.pool.map(lambda i: self._advance(i, targets[i]), range(self.num_envs))))
        self.previous_action = action
        state = self.state()
        poses = torch.from_numpy(state["T_obj"])
        manip = self.field.step(poses)
        reach_now = self._reach(state)
        speeds = torch.from_numpy(np.linalg.norm(state["linvel"], axis=1)), torch.from_numpy(np.linalg.norm(state["angvel"], axis=1))
        unstable |= torch.from_numpy(np.abs(state["T_obj"][:, :3, 3]).max(1) > FAR) | (speeds[0] > FAST)
        tolerances = replace(SUCCESS, linvel=self.rest_speeds[0], angvel=self.rest_speeds[1])
        success = is_success(poses, self.field.refs, *speeds, self.field.mask, tolerances) & ~unstable & self.cfg.end_at_success
        off = torch.from_numpy(self._off_table(state["T_obj"])) & ~unstable
        reward = (total_reward(reaching_reward(self.reach, reach_now), manip.reward, *self.cfg.reward_weights)
                  + self.cfg.success_bonus * success)
        reward = reward.masked_fill(unstable, 0.0)
        self.reach = reach_now
        self.episode_length_buf += 1
        timeout = self.episode_length_buf.cpu() >= self.max_episode_length
        done = success | off | timeout | unstable
        log = {"/step/dbar": manip.normalized.mean(), "/step/reach_m": reach_now.mean(),
               "/step/overspeed": (torch.from_numpy(overspeed(state["qvel"])) & ~unstable).float().mean()}
        if done.any():
            log |= {"/episode/success": success[done].float().mean(), "/episode/off_table": off[done].float().mean(),
                    "/episode/unstable": unstable[done].float().mean()}
        extras = {"time_outs": ((timeout | unstable | off) & ~success).to(self.device), "log": log}
        self.returns += reward
        for i in np.flatnonzero(done.numpy()):
            self.episodes.append({"env": int(i), "object_id": self.slot[i].object_id, "start": self.start_kind[i],
                                  "goal": int(self.goal[i]),
                                  "success": bool(success[i]),
                                  "off_table": bool(off[i]), "unstable": bool(unstable[i]), "return": float(self.returns[i]),
                                  "steps": int(self.episode_length_buf[i]), "final_dbar": float(manip.normalized[i]),
                                  "moved_m": float(np.linalg.norm(state["T_obj"][i, :3, 3] - self.start[i, :3, 3])),
                                  "turned_deg": float(np.degrees(rotation_angle(state["T_obj"][i, :3, :3], self.start[i, :3, :3]))),
                                  "final_reach_m": float(reach_now[i]),
                                  "T_world_obj": state["T_obj"][i], "T_world_tcp": state["T_tcp"][i]})
        self._reset(np.flatnonzero(done.numpy()))
        observations = self.get_observations() if done.any() else self._observations(state)
        return observations, reward.float().to(self.device), done.to(self.device), extras

    def reset_envs(self, ids) -> None:
        """Start new episodes in environments `ids` now (the closed loop, after a stop); the
        ended ones are not recorded in `episodes`."""
        self._reset(np.asarray(ids, dtype=int))

    def set_stage(self, rest_speeds: tuple[float, float], action_scale: tuple[float, float]) -> None:
        """The curricula: the speeds below which a near pose is at rest, the action's size."""
        self.rest_speeds, self.action_scale = rest_speeds, action_scale

    # -- inside --------------------------------------------------------------------------------

    def _advance(self, i: int, targets: np.ndarray) -> bool:
        """One control period of environment i towards joint targets: the substeps, in a thread
        (MuJoCo releases the GIL). True when MuJoCo found the simulation unstable and reset it
        (its clock restarted)."""
        model, data, scene = self.models[i], self.data[i], self.slot[i].scene
        data.ctrl[scene.arm_ctrl] = targets
        start = data.time
        mujoco.mj_step(model, data, nstep=self.substeps)
        mujoco.mj_forward(model, data)
        return data.time < start + self.cfg.control_period - self.cfg.timestep / 2

    def _reset(self, ids: np.ndarray) -> None:
        """New episodes in environments `ids`: randomised physics, a non-graspable resting pose,
        the arm at home, the field anchored at the new pose."""
        for i in ids:
            obj = self.slot[i]
            physics = Physics(self.rng.uniform(*self.cfg.object_friction), self.rng.uniform(*self.cfg.table_friction),
                              self.rng.uniform(*self.cfg.density), float(self.rng.choice(self.cfg.scales)))
            self.physics[i] = physics
            self.models[i] = obj.scene.model(physics)
            pose, self.start_kind[i] = self._start(obj)
            pose[2, 3] *= physics.scale  # resting height scales with the object about its centre of mass
            obj.scene.place(self.models[i], self.data[i], pose, self.home_q)
            self.ik.reset(self.data[i], i)
            refs, grasps = obj.references(physics.scale)
            G = len(refs)
            self.field.refs[i, :G], self.field.mask[i] = torch.from_numpy(refs), torch.arange(self.field.mask.shape[1]) < G
            if self.cfg.objective == "goal":
                self._target(i, obj)
            self.ref_grasps[i, :G] = torch.from_numpy(grasps)
            self.field.keypoints[i] = torch.from_numpy(obj.keypoints * physics.scale)
            self.field.diagonal[i] = obj.diagonal * physics.scale
            self.points[i] = obj.points * physics.scale
            if self.observer is not None:
                self.observer.set_objects(obj.surface[0] * physics.scale, obj.surface[1], [i])
            self.previous_action[i] = 0.0
            self.episode_length_buf[i] = 0
            self.returns[i] = 0.0
        if len(ids):
            state = self.state()
            index = torch.as_tensor(ids)
            self.field.reset(torch.from_numpy(state["T_obj"]), index)
            self.start[ids] = state["T_obj"][ids]
            self.reach[index] = self._reach(state)[index]

    def _target(self, i: int, obj: "_Object") -> None:
        """Environment i's goal: one reference (`goal_index`, or drawn), with its symmetric copies
        (`symmetric_references` lays them out reference-major), the only ones its field sees."""
        goal = self.cfg.goal_index if self.cfg.goal_index is not None else int(self.rng.integers(len(obj.refs)))
        if not 0 <= goal < len(obj.refs):
            raise ValueError(f"goal_index={goal}: {obj.object_id} has {len(obj.refs)} references")
        copies = len(obj.symmetries)
        self.goal[i] = goal
        self.field.mask[i] = False
        self.field.mask[i, goal * copies:(goal + 1) * copies] = True

    def _start(self, obj: "_Object") -> tuple[np.ndarray, str]:
        """An episode's initial object pose at the object's own scale, and its kind (`EnvConfig.starts`)."""
        if self.cfg.starts == "non-graspable" or (self.cfg.starts == "mixed" and self.rng.random() < 0.5):
            return obj.initial.T_world_obj[self.rng.integers(len(obj.initial.T_world_obj))].copy(), "non-graspable"
        candidates = perturbed_references(obj.built[0], PERTURBED_DRAWS, self.rng, self.cfg.perturbation)
        near = near_a_reference(candidates, obj.start_refs)
        return candidates[int(np.argmin(near))].copy(), "perturbed"

    def state(self) -> dict[str, np.ndarray]:
        """The arm's and the object's state in every environment, world frame, float64: what the
        observations are made of, and the ground truth an evaluation reads (the simulator's
        side of the environment; a GPU backend would replace it and `_advance`)."""
        qpos = np.stack([d.qpos for d in self.data])
        qvel = np.stack([d.qvel for d in self.data])
        scene = self.objects[0].scene  # every scene has the same layout (checked in __init__)
        T_obj = from_qpos(qpos[:, scene.qpos:scene.qpos + 7])
        angvel_local = qvel[:, scene.dof + 3:scene.dof + 6]  # a free joint's angular velocity is in its body frame
        tcp = np.stack([d.site_xpos[self.tcp_site] for d in self.data])
        T_tcp = np.tile(np.eye(4), (self.num_envs, 1, 1))
        T_tcp[:, :3, :3] = np.stack([d.site_xmat[self.tcp_site] for d in self.data]).reshape(-1, 3, 3)
        T_tcp[:, :3, 3] = tcp
        return {"q": qpos[:, scene.arm_qpos], "qvel": qvel[:, scene.arm_dof], "tcp": tcp, "T_tcp": T_tcp, "T_obj": T_obj,
                "linvel": qvel[:, scene.dof:scene.dof + 3], "angvel": np.einsum("nij,nj->ni", T_obj[:, :3, :3], angvel_local)}

    def _reach(self, state: dict[str, np.ndarray]) -> torch.Tensor:
        """The hand's distance to the object (m) that the reach term shapes (`EnvConfig.reach_to`)."""
        if self.cfg.reach_to == "surface":
            offsets = self._cloud(state["T_obj"]) - state["tcp"][:, None]
            return torch.from_numpy(np.sqrt(np.square(offsets).sum(-1).min(1)))
        return torch.from_numpy(np.linalg.norm(state["tcp"] - state["T_obj"][:, :3, 3], axis=1))

    def _cloud(self, T_obj: np.ndarray) -> np.ndarray:
        """The object's full point cloud (the shard's observation sample, scaled) at its pose."""
        return self.points @ T_obj[:, :3, :3].transpose(0, 2, 1) + T_obj[:, None, :3, 3]  # matmul: einsum took 8 ms

    @staticmethod
    def _off_table(T_obj: np.ndarray) -> np.ndarray:
        low, high = WORKSPACE
        xy = T_obj[:, :2, 3]
        return (xy < low[:2]).any(1) | (xy > high[:2]).any(1) | (T_obj[:, 2, 3] < -0.02)

    def close(self) -> None:
        self.pool.shutdown()


class _Object:
    """One object as the environments use it: scene variants, initial states, field data."""

    def __init__(self, sets: shards.GraspSets, object_id: str, cfg: EnvConfig, regrasp: RegraspParams) -> None:
        record = sets.record(object_id)
        obj = SimObject(sets.local_assets(object_id))
        self.scene = ArmScene(obj, cfg.scales, cfg.timestep, cfg.robot, cfg.robot_site)
        self.object_id = object_id
        self.built = (np.asarray(record["ref_T_world_obj"], dtype=np.float64),
                      np.asarray(record["ref_T_obj_grasp"], dtype=np.float64))
        """Every reference the build made, with its grasp: what the starts are chosen against, so
        that the reference-count ablation (`EnvConfig.references`) starts every G from the same
        poses and only the field and the success test see the first G."""
        self.refs, self.ref_grasps = (a[:cfg.references] for a in self.built)
        self.symmetries = (cached_symmetries(obj.mesh, obj.assets / "mesh.obj", default_cache_dir() / "symmetries")
                           if cfg.symmetric else np.eye(4)[None])
        """The object's rotational symmetries (`EnvConfig.symmetric`), or the identity alone."""
        params = replace(cfg.initial, region=cfg.drop_region, approach=cfg.approach)  # checks the approach
        self.initial = cached(record, obj, params, regrasp, default_cache_dir() / "initial-states")
        if cfg.max_rise is not None:
            self.initial = within_rise(self.initial, self.built[0], obj.mesh.center_mass, cfg.max_rise)
        self.start_refs = self.references(every=True)[0]
        """All the build's references closed under the symmetries, at the object's own scale: the
        poses a start must lie outside the success tolerances of."""
        self.initial = outside(self.initial, self.start_refs)
        self.keypoints = np.asarray(record["keypoints"], dtype=np.float64)
        self.diagonal = float(np.linalg.norm(np.asarray(record["bbox_max"], dtype=np.float64) - record["bbox_min"]))
        self.points = np.asarray(record["observation_points"], dtype=np.float64)
        self.surface = surface_sample(obj.mesh)
        """The dense surface sample and normals the partial-cloud observer projects."""

    def references(self, scale: float = 1.0, every: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The references and their grasps (object frame) of the object at `scale`, closed under
        its symmetries: the scaled object rests as much higher as its centre of mass is, and a
        grasp and a symmetry's centre in the object frame move with the scaled surface. The first
        G (the field's), or with `every` all the build's (the starts')."""
        refs, grasps = (a.copy() for a in (self.built if every else (self.refs, self.ref_grasps)))
        group = self.symmetries.copy()
        refs[:, 2, 3] *= scale
        grasps[:, :3, 3] *= scale
        group[:, :3, 3] *= scale
        return symmetric_references(refs, grasps, group)


def overspeed(qvel: np.ndarray) -> np.ndarray:
    """Per arm (the joints' speeds, (N, 7)), whether a joint moves faster than Franka allows: the
    sign of servo chatter (`EnvConfig.timestep`), which the training log reports per step."""
    return (np.abs(qvel) > QDOT_MAX).any(-1)


def home_configuration(model: mujoco.MjModel) -> np.ndarray:
    """The arm's joint positions with the hand at the gripper home, by IK from the ready pose
    (the arm's kinematics alone: the same in every object's scene)."""
    data = mujoco.MjData(model)
    data.qpos[[model.joint(name).qposadr[0] for name in JOINTS]] = READY_Q
    return DiffIK(model).solve(model, data, HOME + HOME_ROTATION.apply([0.0, 0.0, TCP_Z]), HOME_ROTATION)
