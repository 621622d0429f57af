"""A hand-coded pusher on the teacher's near-push starts: whether this arm, IK and contact
physics can do the push that PPO plateaus on (BENCHMARKS.md, issue 18, checks L–R).

    .venv/bin/python benchmarks/scripted_push.py --graspsets OUT [--objects a,b] [--envs 16] [--episodes 64] \
        [--tilt-deg 30] [--env '{"starts": "perturbed", "perturbation": 0.3}'] [--json FILE]

Per episode it reads the privileged state (the object's pose and its nearest reference, as the
critic does). While the object's centre is more than `SHIFT_DONE` from that reference's, it
slides it there: goes down behind the object and pushes through its centre towards the
reference. Then it turns the object about the vertical towards the reference: it takes the
object's long horizontal axis from its cloud, goes down beside one end of it, pushes that end
sideways (the torque's sign from the yaw still to go), and lifts the hand away once the yaw
is within `--done-deg`, so that the object can come to rest; `--tilt-deg` leans the hand
forward so that the fingertips lead. It does not learn: its success is what deliberate pushing
reaches on the same starts with the same actions (6D relative commands at the environment's
action scale) and the same success test.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from gomp.envs import GompEnv
from gomp.runners.teacher import TURNED
from gomp_data.gripper import FINGER_Z, TCP_Z

APPROACH, PUSH, LIFT = 0, 1, 2
HALF_TURNS = (Rotation.identity(), Rotation.from_euler("z", np.pi))
CLEAR = 0.06
"""Height of the hand's fingertips above the object's top while it travels (m)."""
TIP_BELOW_TCP = FINGER_Z[1] - TCP_Z
"""The closed fingertips beyond the TCP along the approach (m)."""
TIP_HEIGHT = 0.02
"""The highest the fingertips push (m): low, since a reference pose stands a book or a box on
its narrow face, which a push 2–4 cm up tips over rather than slides (BENCHMARKS.md, check S)."""
STANDOFF = 0.05
"""How far from the object's side the TCP goes down (m): the palm reaches 3.15 cm from the TCP
along the push (half its thickness), leaving about 2 cm."""
PUSH_STEP = 0.01
"""How far the hand pushes in a control period (m): slowly, 0.1 m/s."""
LEVER = 0.35
"""Where along the long axis the hand pushes, as a share of the object's half-length from its centre."""
MAX_PUSH = 0.1
"""The longest push commanded before the hand lifts and plans again (m)."""
SHIFT_DONE = 0.02
"""How near the object's centre must come to the reference's on the table before the pusher
turns it (m): within the success test's 5 cm, with room for the turn's own slide."""
PATIENCE = 60
"""Steps a phase may take before the pusher gives up on it and plans again (a hand that cannot
get down beside the object, or an object that does not come to rest within the tolerance)."""


def yaw_to_go(T_obj: np.ndarray, T_ref: np.ndarray) -> float:
    """The vertical component of the rotation vector from the object's orientation to the
    reference's (rad): the turn about the vertical still to go, while the object has not tipped."""
    return float(Rotation.from_matrix(T_ref[:3, :3] @ T_obj[:3, :3].T).as_rotvec()[2])


def plan(cloud: np.ndarray, yaw: float, side: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Where to start a push (the TCP's position beside the object), its horizontal direction,
    and the object's top height: the end of the long axis on `side` (±1), pushed so that the
    torque about the centre has the yaw's sign."""
    xy = cloud[:, :2]
    centre = xy.mean(0)
    _, _, axes = np.linalg.svd(xy - centre, full_matrices=False)
    u = axes[0] * side
    v = np.array([-u[1], u[0]])  # u turned +90° about z
    along, across = (xy - centre) @ u, (xy - centre) @ v
    push = v * np.sign(yaw)  # (a·u) × (F·v) = a·F·z: a push along +v at the +u end turns the object positively
    end = centre + LEVER * along.max() * u
    start = end - push * (np.abs(across).max() + STANDOFF)
    return np.array([*start, tcp_height(cloud)]), push, float(cloud[:, 2].max())


def plan_shift(cloud: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Where to start a slide of the object towards `target` (a table point, xy) and its
    direction, as `plan` gives a turn's: the TCP behind the object's centre, on the line to the
    target, so that the push passes through the centre and turns it least."""
    xy = cloud[:, :2]
    centre = xy.mean(0)
    push = (target - centre) / max(float(np.linalg.norm(target - centre)), 1e-9)
    start = centre - push * (-((xy - centre) @ push).min() + STANDOFF)
    return np.array([*start, tcp_height(cloud)]), push, float(cloud[:, 2].max())


def tcp_height(cloud: np.ndarray) -> float:
    """The TCP's height for a push: the fingertips at half the object's height, within 8 mm to
    `TIP_HEIGHT` above the table."""
    return float(np.clip(0.5 * cloud[:, 2].max(), 0.008, TIP_HEIGHT)) + TIP_BELOW_TCP


def hand_rotation(push: np.ndarray, tilt: float) -> Rotation:
    """The hand turned so that its thin side (gripper y) faces along the push and leaning
    `tilt` (rad) forward about the horizontal across it, so that the fingertips lead: pointing
    straight down, the palm juts 2.1 cm (y) and 7.5 cm (x) beyond the closed fingers, and meets
    a standing object's face first, 4.6 cm above the fingertips."""
    d = np.array([*push, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    approach = -np.cos(tilt) * up + np.sin(tilt) * d
    y = np.cos(tilt) * d + np.sin(tilt) * up
    return Rotation.from_matrix(np.stack([np.cross(y, approach), y, approach], axis=1))


class Pusher:
    """The hand-coded pusher for a batch of environments: per environment, a phase (approach,
    push, lift) and the push it is making."""

    def __init__(self, env: GompEnv, tilt: float, done: float, seed: int) -> None:
        self.env, self.tilt, self.done = env, tilt, done
        n = env.num_envs
        self.rng = np.random.default_rng(seed)
        self.phase = np.full(n, APPROACH)
        self.goal, self.direction = np.zeros((n, 3)), np.zeros((n, 2))
        self.sign, self.top, self.pushed = np.zeros(n), np.zeros(n), np.zeros(n)
        self.sliding = np.zeros(n, dtype=bool)
        """Whether the current push slides the object towards the reference (else it turns it)."""
        self.steps = np.zeros(n, dtype=int)
        """Steps spent in the current phase."""

    def yaw(self, i: int, T_obj: np.ndarray) -> float:
        """The yaw still to go towards the reference nearest now (`field.anchor`; it may change
        during a push, which then ends at the sign's change)."""
        return yaw_to_go(T_obj, self.env.field.refs[i, self.env.field.anchor[i]].numpy())

    def shift(self, i: int, T_obj: np.ndarray) -> np.ndarray:
        """The table offset (xy, m) from the object's centre to the nearest reference's."""
        return self.env.field.refs[i, self.env.field.anchor[i], :2, 3].numpy() - T_obj[:2, 3]

    def replan(self, i: int, T_obj: np.ndarray, cloud: np.ndarray) -> None:
        yaw, shift = self.yaw(i, T_obj), self.shift(i, T_obj)
        self.sliding[i] = np.linalg.norm(shift) > SHIFT_DONE
        if self.sliding[i]:
            self.goal[i], self.direction[i], self.top[i] = plan_shift(cloud, cloud[:, :2].mean(0) + shift)
        else:
            self.goal[i], self.direction[i], self.top[i] = plan(cloud, yaw, self.rng.choice([-1.0, 1.0]))
        self.sign[i], self.pushed[i], self.phase[i], self.steps[i] = np.sign(yaw), 0.0, APPROACH, 0

    def pushed_enough(self, i: int, T_obj: np.ndarray, yaw: float) -> bool:
        """Whether the current push is over: the slide within `SHIFT_DONE` (or past the
        reference), the turn within `done` (or past it), or either longer than `MAX_PUSH`."""
        if self.pushed[i] > MAX_PUSH:
            return True
        if self.sliding[i]:
            shift = self.shift(i, T_obj)
            return np.linalg.norm(shift) < SHIFT_DONE or float(shift @ self.direction[i]) < 0
        return abs(np.degrees(yaw)) < self.done or np.sign(yaw) != self.sign[i]

    def finished(self, i: int, T_obj: np.ndarray, yaw: float) -> bool:
        """Whether the object is where the pusher wants it: near the reference and turned to it."""
        return np.linalg.norm(self.shift(i, T_obj)) <= SHIFT_DONE and abs(np.degrees(yaw)) < self.done

    def actions(self, state: dict, cloud: np.ndarray) -> np.ndarray:
        """This step's commands (N, 6) in [−1, 1] from the environments' state and the objects'
        clouds (N, P, 3): position towards each phase's target, the hand turned towards its
        pushing orientation. Commands are measured from the IK's own targets, which may lead the
        hand (`ik.CARRY`), so that a lagging hand is not sent further than asked."""
        tcp, scale = state["tcp"], self.env.action_scale
        held, held_rotation = self.env.ik.position, self.env.ik.rotation
        target, turn = tcp.copy(), np.zeros((len(tcp), 3))
        for i in range(len(tcp)):
            yaw = self.yaw(i, state["T_obj"][i])
            now = held_rotation[i]
            turns = [(hand_rotation(self.direction[i], self.tilt) * half * now.inv()).as_rotvec() for half in HALF_TURNS]
            turn[i] = min(turns, key=np.linalg.norm)  # the hand is symmetric about its approach axis
            high = self.top[i] + CLEAR + TIP_BELOW_TCP
            if self.phase[i] == APPROACH:
                aloft = tcp[i, 2] >= high - 0.01
                if np.linalg.norm(tcp[i, :2] - self.goal[i, :2]) > (0.01 if aloft else 0.03):  # up, across, down
                    target[i] = [*self.goal[i, :2], high] if aloft else [*tcp[i, :2], high]
                    if not aloft:
                        turn[i] = 0.0  # no turning low beside the object
                elif np.linalg.norm(turn[i]) > 0.1:
                    target[i] = [*self.goal[i, :2], high]  # turned before going down beside the object
                else:
                    target[i] = self.goal[i]
                    if abs(tcp[i, 2] - self.goal[i, 2]) < 0.005:
                        self.phase[i], self.steps[i] = PUSH, 0
            elif self.phase[i] == PUSH:
                target[i] = [*(tcp[i, :2] + self.direction[i] * PUSH_STEP), self.goal[i, 2]]
                self.pushed[i] += PUSH_STEP
                if self.pushed_enough(i, state["T_obj"][i], yaw):
                    self.phase[i], self.steps[i] = LIFT, 0
            if self.phase[i] == LIFT:
                target[i] = [*tcp[i, :2], high + 0.05]
                if tcp[i, 2] > high + 0.04 and not self.finished(i, state["T_obj"][i], yaw):
                    self.replan(i, state["T_obj"][i], cloud[i])  # not there yet: again
            self.steps[i] += 1
            if self.steps[i] > PATIENCE and self.phase[i] != PUSH:
                self.replan(i, state["T_obj"][i], cloud[i])
        return np.concatenate([np.clip((target - held) / scale[0], -1, 1), np.clip(turn / scale[1], -1, 1)], axis=1)


def run(env: GompEnv, pusher: Pusher, episodes: int) -> list[dict]:
    """Episodes of the pusher until `episodes` have ended."""
    state, cloud = env.state(), env.get_observations()["cloud"].double().numpy()
    for i in range(env.num_envs):
        pusher.replan(i, state["T_obj"][i], cloud[i])
    while len(env.episodes) < episodes:
        observations, _, done, _ = env.step(torch.from_numpy(pusher.actions(state, cloud)).float())
        state, cloud = env.state(), observations["cloud"].double().numpy()
        for i in np.flatnonzero(done.numpy()):
            pusher.replan(i, state["T_obj"][i], cloud[i])
    return list(env.episodes)[:episodes]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--graspsets", required=True)
    parser.add_argument("--objects")
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--env", default='{"starts": "perturbed", "perturbation": 0.3}',
                        help="EnvConfig fields, JSON")
    parser.add_argument("--done-deg", type=float, default=6.0)
    parser.add_argument("--tilt-deg", type=float, default=0.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json")
    args = parser.parse_args()
    env = GompEnv(args.graspsets, args.envs, objects=args.objects.split(",") if args.objects else None, seed=args.seed,
                  **json.loads(args.env))
    try:
        episodes = run(env, Pusher(env, np.radians(args.tilt_deg), args.done_deg, args.seed), args.episodes)
    finally:
        env.close()
    by_object: dict[str, list] = {}
    for e in episodes:
        by_object.setdefault(e["object_id"], []).append(e)
    summary = {"episodes": len(episodes), "success_rate": float(np.mean([e["success"] for e in episodes])),
               "object_mean_success_rate": float(np.mean([np.mean([e["success"] for e in v]) for v in by_object.values()])),
               "tipped": float(np.mean([e["turned_deg"] >= TURNED for e in episodes])),
               "mean_steps": float(np.mean([e["steps"] for e in episodes])),
               "objects": {k: {"episodes": len(v), "success_rate": float(np.mean([e["success"] for e in v])),
                               "tipped": float(np.mean([e["turned_deg"] >= TURNED for e in v]))}
                           for k, v in sorted(by_object.items())}}
    print(json.dumps(summary, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
