"""A hand-coded pusher on the teacher's near-push starts: whether this arm, IK and contact
physics can do the push that PPO plateaus on (BENCHMARKS.md, issue 18, checks L–R).

    .venv/bin/python benchmarks/scripted_push.py --graspsets OUT [--objects a,b] [--envs 16] [--episodes 64] \
        [--tilt-deg 30] [--controller phased|feedback] [--env '{"starts": "perturbed", "perturbation": 0.3}'] [--json FILE]

Per episode it reads the privileged state (the object's pose and its nearest reference, as the
critic does). While the object's centre is more than `SHIFT_DONE` from that reference's, it
slides it there: goes down behind the object and pushes through its centre towards the
reference. Then it turns the object about the vertical towards the reference: it takes the
object's long horizontal axis from its cloud, goes down beside one end of it, pushes that end
sideways (the torque's sign from the yaw still to go), and lifts the hand away once the yaw
is within `--done-deg`, so that the object can come to rest; `--tilt-deg` leans the hand
forward so that the fingertips lead. It does not learn: its success is what deliberate pushing
reaches on the same starts with the same actions (6D relative commands at the environment's
action scale) and the same success test. `--controller feedback` makes the same pushes with
no memory (`Feedback`): each step's command is a function of that step's state, which an actor
can copy (check Z2).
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


def yaw_to_go(T_obj: np.ndarray, T_ref: np.ndarray) -> np.ndarray:
    """The vertical component of the rotation vector from the object's orientation to the
    reference's (rad): the turn about the vertical still to go, while the object has not tipped.
    Any leading axes are a batch, as in every helper here."""
    return Rotation.from_matrix(T_ref[..., :3, :3] @ np.swapaxes(T_obj[..., :3, :3], -1, -2)).as_rotvec()[..., 2]


def across(direction: np.ndarray) -> np.ndarray:
    """A horizontal direction (xy) turned +90° about the vertical."""
    return np.stack([-direction[..., 1], direction[..., 0]], axis=-1)


def plan(cloud: np.ndarray, yaw, side) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where to start a push (the TCP's position beside the object), its horizontal direction,
    and the object's top height: the end of the long axis on `side` (±1), pushed so that the
    torque about the centre has the yaw's sign."""
    xy = cloud[..., :2]
    offsets = xy - xy.mean(-2, keepdims=True)
    _, _, axes = np.linalg.svd(offsets, full_matrices=False)
    u = axes[..., 0, :] * np.asarray(side)[..., None]
    v = across(u)
    push = v * np.where(np.asarray(yaw) < 0, -1.0, 1.0)[..., None]  # (a·u) × (F·v) = a·F·z: a push along +v at the +u end turns it positively
    end = xy.mean(-2) + LEVER * (offsets @ u[..., None])[..., 0].max(-1)[..., None] * u
    start = end - push * (np.abs(offsets @ v[..., None])[..., 0].max(-1) + STANDOFF)[..., None]
    return np.concatenate([start, tcp_height(cloud)[..., None]], -1), push, cloud[..., 2].max(-1)


def plan_shift(cloud: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where to start a slide of the object towards `target` (a table point, xy) and its
    direction, as `plan` gives a turn's: the TCP behind the object's centre, on the line to the
    target, so that the push passes through the centre and turns it least."""
    xy = cloud[..., :2]
    centre = xy.mean(-2)
    push = (target - centre) / np.maximum(np.linalg.norm(target - centre, axis=-1), 1e-9)[..., None]
    behind = -((xy - centre[..., None, :]) @ push[..., None])[..., 0].min(-1)
    start = centre - push * (behind + STANDOFF)[..., None]
    return np.concatenate([start, tcp_height(cloud)[..., None]], -1), push, cloud[..., 2].max(-1)


def travel_height(top):
    """The TCP's height while it travels above an object whose top is at `top` (m)."""
    return top + CLEAR + TIP_BELOW_TCP


def commands(target: np.ndarray, turn: np.ndarray, held: np.ndarray, scale) -> np.ndarray:
    """Commands (N, 6) in [−1, 1] at the action scale `scale`: to the TCP positions `target` from
    the IK's held ones, which may lead the hand (`ik.CARRY`), so that a lagging hand is not sent
    further than asked, and the rotation vectors `turn`."""
    return np.concatenate([np.clip((target - held) / scale[0], -1, 1), np.clip(turn / scale[1], -1, 1)], axis=1)


def nearest_references(env: GompEnv) -> np.ndarray:
    """Each environment's nearest reference now (`field.anchor`), (N, 4, 4): the privileged state
    a pusher steers by."""
    return env.field.refs[torch.arange(env.num_envs), env.field.anchor].numpy()


def tcp_height(cloud: np.ndarray) -> np.ndarray:
    """The TCP's height for a push: the fingertips at half the object's height, within 8 mm to
    `TIP_HEIGHT` above the table."""
    return np.clip(0.5 * cloud[..., 2].max(-1), 0.008, TIP_HEIGHT) + TIP_BELOW_TCP


def hand_rotation(push: np.ndarray, tilt: float) -> Rotation:
    """The hand turned so that its thin side (gripper y) faces along the push and leaning
    `tilt` (rad) forward about the horizontal across it, so that the fingertips lead: pointing
    straight down, the palm juts 2.1 cm (y) and 7.5 cm (x) beyond the closed fingers, and meets
    a standing object's face first, 4.6 cm above the fingertips."""
    d = np.concatenate([push, np.zeros_like(push[..., :1])], -1)
    up = np.array([0.0, 0.0, 1.0])
    approach = -np.cos(tilt) * up + np.sin(tilt) * d
    y = np.cos(tilt) * d + np.sin(tilt) * up
    return Rotation.from_matrix(np.stack([np.cross(y, approach), y, approach], axis=-1))


def hand_turn(push: np.ndarray, tilt: float, now: Rotation) -> np.ndarray:
    """The rotation vector from the hand's orientation `now` to its pushing one, the shorter of
    the two: the hand is symmetric about its approach axis."""
    turns = np.stack([(hand_rotation(push, tilt) * half * now.inv()).as_rotvec() for half in HALF_TURNS])
    first = np.linalg.norm(turns[0], axis=-1) <= np.linalg.norm(turns[1], axis=-1)
    return np.where(first[..., None], turns[0], turns[1])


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
        return float(yaw_to_go(T_obj, nearest_references(self.env)[i]))

    def shift(self, i: int, T_obj: np.ndarray) -> np.ndarray:
        """The table offset (xy, m) from the object's centre to the nearest reference's."""
        return nearest_references(self.env)[i, :2, 3] - T_obj[:2, 3]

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
            turn[i] = hand_turn(self.direction[i], self.tilt, held_rotation[i])
            high = travel_height(self.top[i])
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
        return commands(target, turn, held, scale)


IN_LINE = 0.015
"""How far off a push's line the TCP may be, across it or at its start, and still push (m)."""
FUNNEL = 0.05
"""Over how much horizontal distance to a push's start the hand comes down from its travelling
height to the push's (m): a height that is a smooth function of where the hand is, which a
network fits better than a switch (check Z2)."""
UNDER_FUNNEL = 0.015
"""How far below the funnel the hand still moves across at full share (m); twice as far below,
it only rises."""
AHEAD = 0.06
"""How far past a push's start the TCP may be and still push (m): the palm is at the object's face."""
CARRY_ON = (0.01, 0.045)
"""A push under way (the hand in line, `in_line`) goes on while the slide is more than 1 cm from
the reference, though a new slide starts only above `SHIFT_DONE`, and a turn goes on while the
slide stays within 4.5 cm: thresholds of this pusher's own, which keep it from switching between
a slide and a turn at every step near `SHIFT_DONE`."""


class Feedback:
    """The pusher as a function of the state alone, so that an actor can copy it and DAgger can
    label the states the actor reaches (check Z: the phased `Pusher`'s command depends on a phase
    the actor does not see). Each step it plans both kinds of push for every environment at once
    (the slide through the centre; the turn, at the end of the long axis nearer the hand) and
    reads what to do from where the hand is: on a push's line, from 1.5 cm before its start to
    6 cm past it, at its height, it pushes; anywhere else it aims at the start, down a funnel
    whose height falls as the hand closes on it, rising first where the hand is below the funnel
    (check Z2: a network fits this smooth command better than switches). There is no memory, so
    no patience and no longest push: a push that goes wrong takes the hand off its line, and the
    hand goes up and plans again."""

    def __init__(self, env: GompEnv, tilt: float, done: float) -> None:
        self.env, self.tilt, self.done = env, tilt, done

    def replan(self, i: int, T_obj: np.ndarray, cloud: np.ndarray) -> None:
        """Nothing to plan: every step plans afresh (the phased pusher's interface, for `run`)."""

    def push(self, T_obj: np.ndarray, cloud: np.ndarray, tcp: np.ndarray) -> tuple[np.ndarray, ...]:
        """The push to make now in each environment: its start (the TCP's position), direction,
        the object's top, and whether there is one: none where the object is within `SHIFT_DONE`
        (or 1 cm, a slide under way: `CARRY_ON`) and `done` of its nearest reference. Where both
        ends' turns are in line (a small object), the first end's is taken."""
        refs = nearest_references(self.env)
        shift, yaw = refs[:, :2, 3] - T_obj[:, :2, 3], yaw_to_go(T_obj, refs)
        far, turned = np.linalg.norm(shift, axis=1), np.abs(np.degrees(yaw)) < self.done
        slide = plan_shift(cloud, cloud[..., :2].mean(1) + shift)
        ends = [plan(cloud, yaw, side) for side in (-1.0, 1.0)]
        distances = [np.linalg.norm(end[0][:, :2] - tcp[:, :2], axis=1) for end in ends]
        in_turn = [in_line(tcp, *end[:2]) for end in ends]
        second = ~in_turn[0] & (in_turn[1] | (distances[1] < distances[0]))
        turn = tuple(choose(second, b, a) for a, b in zip(*ends))
        sliding = in_line(tcp, *slide[:2]) & (far > CARRY_ON[0])
        turning = (in_turn[0] | in_turn[1]) & ~turned & (far < CARRY_ON[1])
        sliding |= ~turning & (far > SHIFT_DONE)
        return (*(choose(sliding, a, b) for a, b in zip(slide, turn)), sliding | ~turned)

    def actions(self, state: dict, cloud: np.ndarray) -> np.ndarray:
        """This step's commands (N, 6) in [−1, 1], as `Pusher.actions` gives them, from the state alone."""
        tcp, scale = state["tcp"], self.env.action_scale
        held, held_rotation = self.env.ik.position, self.env.ik.rotation
        start, direction, top, pushing = self.push(state["T_obj"], cloud, tcp)
        high = travel_height(top)
        # a funnel: the height aimed at falls from `high` to the push's as the hand closes on the start
        closing = np.clip((np.linalg.norm(tcp[:, :2] - start[:, :2], axis=1) - IN_LINE) / FUNNEL, 0.0, 1.0)
        height = start[:, 2] + closing * (high - start[:, 2])
        # below the funnel the hand rises first, moving across only as it nears the funnel's height
        across_share = np.clip((tcp[:, 2] - height + 2 * UNDER_FUNNEL) / UNDER_FUNNEL, 0.0, 1.0)[:, None]
        target = np.concatenate([tcp[:, :2] + across_share * (start[:, :2] - tcp[:, :2]), height[:, None]], 1)
        turn = across_share * hand_turn(direction, self.tilt, held_rotation)
        on = in_line(tcp, start, direction)
        target[on] = np.concatenate([tcp[on, :2] + direction[on] * PUSH_STEP, start[on, 2:]], 1)
        there = ~pushing  # out of the way, so that the object comes to rest
        target[there] = np.concatenate([tcp[there, :2], high[there, None] + 0.05], 1)
        turn[there] = 0.0
        return commands(target, turn, held, scale)


def choose(where: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per environment (the first axis), `a` where `where` holds, else `b`."""
    return np.where(where.reshape(-1, *[1] * (a.ndim - 1)), a, b)


def in_line(tcp: np.ndarray, start: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Whether the TCP is where a push from `start` along `direction` goes on: at its height,
    on its line, between its start and `AHEAD` beyond it."""
    offset = tcp[..., :2] - start[..., :2]
    along, sideways = (offset * direction).sum(-1), (offset * across(direction)).sum(-1)
    return (np.abs(tcp[..., 2] - start[..., 2]) < 0.01) & (np.abs(sideways) < IN_LINE) & (-IN_LINE < along) & (along < AHEAD)


def run(env: GompEnv, pusher: Pusher | Feedback, episodes: int) -> tuple[list[dict], float]:
    """Episodes of the pusher until `episodes` have ended, and the share of env-steps in which a
    joint moved faster than Franka allows (servo chatter, `EnvConfig.timestep`)."""
    state, cloud = env.state(), env.get_observations()["cloud"].double().numpy()
    for i in range(env.num_envs):
        pusher.replan(i, state["T_obj"][i], cloud[i])
    overspeed = []
    while len(env.episodes) < episodes:
        observations, _, done, extras = env.step(torch.from_numpy(pusher.actions(state, cloud)).float())
        overspeed.append(float(extras["log"]["/step/overspeed"]))
        state, cloud = env.state(), observations["cloud"].double().numpy()
        for i in np.flatnonzero(done.numpy()):
            pusher.replan(i, state["T_obj"][i], cloud[i])
    return list(env.episodes)[:episodes], float(np.mean(overspeed))


CONTROLLERS = ("phased", "feedback")
"""The pushers by name: the state machine (`Pusher`), the pusher read from the state alone (`Feedback`)."""


def make_pusher(env: GompEnv, controller: str, tilt: float, done: float, seed: int) -> Pusher | Feedback:
    """The pusher `controller` names: "phased" (`Pusher`) or "feedback" (`Feedback`)."""
    return Pusher(env, tilt, done, seed) if controller == "phased" else Feedback(env, tilt, done)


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
    parser.add_argument("--controller", choices=CONTROLLERS, default="phased",
                        help="the state machine, or the pusher read from the state alone")
    parser.add_argument("--json")
    args = parser.parse_args()
    env = GompEnv(args.graspsets, args.envs, objects=args.objects.split(",") if args.objects else None, seed=args.seed,
                  **json.loads(args.env))
    try:
        episodes, overspeed = run(env, make_pusher(env, args.controller, np.radians(args.tilt_deg), args.done_deg, args.seed),
                                  args.episodes)
    finally:
        env.close()
    by_object: dict[str, list] = {}
    for e in episodes:
        by_object.setdefault(e["object_id"], []).append(e)
    summary = {"episodes": len(episodes), "success_rate": float(np.mean([e["success"] for e in episodes])),
               "object_mean_success_rate": float(np.mean([np.mean([e["success"] for e in v]) for v in by_object.values()])),
               "tipped": float(np.mean([e["turned_deg"] >= TURNED for e in episodes])),
               "mean_steps": float(np.mean([e["steps"] for e in episodes])), "timestep": env.cfg.timestep,
               "overspeed": overspeed,
               "objects": {k: {"episodes": len(v), "success_rate": float(np.mean([e["success"] for e in v])),
                               "tipped": float(np.mean([e["turned_deg"] >= TURNED for e in v]))}
                           for k, v in sorted(by_object.items())}}
    print(json.dumps(summary, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
