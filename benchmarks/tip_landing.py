"""Where a tipped cup comes to rest: the topple that the cups' starts need, done by an ideal
pusher, so that what remains is the physics of the landing (BENCHMARKS.md, issue 18, check T).

    .venv/bin/python benchmarks/tip_landing.py --graspsets OUT --objects 065-a_cups,065-d_cups [--envs 24] \
        [--episodes 96] [--force 1.5] [--env '{"symmetric": true, "max_rise": 0.005, "rest_speeds": [0.01, 0.1]}'] [--json FILE]

Per episode it plans the tip (`tip_direction`: towards the reference that the object's quarter
turn about a bottom edge lands nearest) and, with the arm held at home, pushes the
object's top along that direction with an external force (MuJoCo's `xfrc_applied`) of `--force`
times what tips it on a pivot that holds (m·g·r/h: r the far bottom edge's distance from the
centre, h the top's height), until it has tipped 40°; then lets it settle. Nothing of the hand's
reach, servo lag or contacts is left: it measures whether an object toppled the right way comes
to rest within the success test's 15° of a reference's orientation, and how far along and across
the push it goes (the object is tipped where it stands, not slid first to where its landing
would meet the reference, so the success, which asks for the position too, is a lower bound).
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
from gomp_data.poses import rotation_angle

RELEASE = np.radians(40.0)
"""The tilt at which the force stops: past it these cups fall on their own."""
ONE_TOPPLE = np.radians(135.0)
"""References further than this from the start are left to more than one topple (a cup on its
rim whose reference stands it on its base is half a turn away) and not planned for."""
MAX_SLIDE = 0.03
"""How far the object may slide under the force before it stops (m): a pivot that did not hold."""
RAMP_FROM, RAMP_STEPS = 0.3, 10
"""The force grows from 0.3 of `--force` to all of it over the first second, so that a tip that
needs less is not pushed harder than it needs."""


def tilt_of(T_obj: np.ndarray, T_start: np.ndarray) -> float:
    """How far the object has tipped from its start (rad): the angle between its start's
    vertical and that vertical now, turned with the object."""
    up = T_obj[:3, :3] @ T_start[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    return float(np.arccos(np.clip(up[2], -1.0, 1.0)))


def edge_distance(cloud: np.ndarray, centre: np.ndarray, direction: np.ndarray) -> float:
    """How far the object's bottom reaches from `centre` along `direction` (m): the pivot edge's
    distance when its top is pushed that way."""
    bottom = cloud[cloud[:, 2] < cloud[:, 2].min() + 0.005, :2]
    return float(((bottom - centre) @ direction).max())


def tip_direction(T_obj: np.ndarray, cloud: np.ndarray, refs: np.ndarray) -> np.ndarray:
    """The horizontal direction to push the object's top along (zero where no reference is one
    topple away): per reference, the smallest rotation to it, whose horizontal axis k tips the
    top along k × z, and the landing, the centre of mass moved along that direction by the far
    bottom edge's distance and the centre's height (a quarter turn about that edge); the
    reference whose landing is nearest is chosen, as a planner would that did not slide the
    object first."""
    centre = T_obj[:2, 3]
    best, direction = np.inf, np.zeros(2)
    for R in refs:
        k = Rotation.from_matrix(R[:3, :3] @ T_obj[:3, :3].T).as_rotvec()
        if np.linalg.norm(k[:2]) < 1e-6 or np.linalg.norm(k) > ONE_TOPPLE:
            continue
        p = np.array([k[1], -k[0]]) / np.linalg.norm(k[:2])  # k × z, horizontal
        landing = centre + p * (edge_distance(cloud, centre, p) + T_obj[2, 3])
        if np.linalg.norm(landing - R[:2, 3]) < best:
            best, direction = np.linalg.norm(landing - R[:2, 3]), p
    return direction


def outcome(T_obj: np.ndarray, T_start: np.ndarray, refs: np.ndarray) -> dict:
    """Whether an episode's object tipped over from its start, and its angle (degrees) to the
    nearest of its episode's references (G, 4, 4) in orientation, which the success test
    compares with 15°."""
    angles = np.degrees([rotation_angle(T_obj[:3, :3], R[:3, :3]) for R in refs])
    return {"tipped_over": bool(tilt_of(T_obj, T_start) > np.radians(TURNED)), "angle_deg": float(angles.min())}


def tip_force(env: GompEnv, i: int, cloud: np.ndarray, direction: np.ndarray, factor: float) -> tuple[np.ndarray, np.ndarray]:
    """The force (world, N) and the point where it pushes: the object's top on the side behind
    `direction`, `factor` times m·g·r/h."""
    top = cloud[cloud[:, 2] > cloud[:, 2].max() - 0.005]
    point = top[np.argmin(top[:, :2] @ direction)]
    r = edge_distance(cloud, cloud[:, :2].mean(0), direction)
    h = float(point[2] - cloud[:, 2].min())
    mass = env.models[i].body_mass[env.slot[i].scene.body]
    return np.array([*direction, 0.0]) * factor * mass * 9.81 * r / h, point


def summarise(episodes: list[dict]) -> dict:
    """Overall and per object: success, the share tipped over, the share whose orientation ended
    within 15° (the success test's) and 30° of a reference's, the median angle, and how far the
    tipped ones moved along the planned direction (a quarter turn about the edge moves the centre
    r + h, 5–8 cm for these cups) and across it (a roll)."""
    def rates(group: list[dict]) -> dict:
        tipped = [e for e in group if e["tipped_over"]]
        return {"episodes": len(group), "planned": float(np.mean([e["planned"] for e in group])),
                "success_rate": float(np.mean([e["success"] for e in group])),
                "tipped_over": len(tipped) / len(group),
                "within_15deg": float(np.mean([e["angle_deg"] < 15.0 for e in group])),
                "within_30deg": float(np.mean([e["angle_deg"] < 30.0 for e in group])),
                "median_angle_deg": float(np.median([e["angle_deg"] for e in group])),
                "median_along_m_tipped": float(np.median([e["along_m"] for e in tipped])) if tipped else None,
                "median_abs_across_m_tipped": float(np.median([abs(e["across_m"]) for e in tipped])) if tipped else None}

    by_object: dict[str, list] = {}
    for e in episodes:
        by_object.setdefault(e["object_id"], []).append(e)
    kept = ("object_id", "planned", "success", "tipped_over", "angle_deg", "along_m", "across_m")
    return rates(episodes) | {"objects": {k: rates(v) for k, v in sorted(by_object.items())},
                              "episode_records": [{k: e[k] for k in kept} for e in episodes]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--graspsets", required=True)
    parser.add_argument("--objects")
    parser.add_argument("--envs", type=int, default=24)
    parser.add_argument("--episodes", type=int, default=96)
    parser.add_argument("--force", type=float, default=1.5)
    parser.add_argument("--env", default='{"symmetric": true, "max_rise": 0.005, "rest_speeds": [0.01, 0.1]}')
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json")
    args = parser.parse_args()
    env = GompEnv(args.graspsets, args.envs, objects=args.objects.split(",") if args.objects else None, seed=args.seed,
                  **json.loads(args.env))
    n = env.num_envs
    planned = np.zeros((n, 2))
    pushing = np.ones(n, dtype=bool)
    force, point = np.zeros((n, 3)), np.zeros((n, 3))
    episodes: list[dict] = []

    def plan(i: int, state: dict, cloud: np.ndarray) -> None:
        refs = env.field.refs[i].numpy()[env.field.mask[i].numpy()]
        planned[i] = tip_direction(state["T_obj"][i], cloud[i], refs)
        force[i], point[i] = tip_force(env, i, cloud[i], planned[i], args.force)
        pushing[i] = True

    state, cloud = env.state(), env.get_observations()["cloud"].double().numpy()
    for i in range(n):
        plan(i, state, cloud)
    try:
        while len(episodes) < args.episodes:
            for i in range(n):
                body = env.slot[i].scene.body
                data = env.data[i]
                slid = np.linalg.norm(state["T_obj"][i][:2, 3] - env.start[i][:2, 3]) > MAX_SLIDE
                if pushing[i] and (tilt_of(state["T_obj"][i], env.start[i]) > RELEASE or slid):
                    pushing[i] = False
                ramp = min(1.0, RAMP_FROM + (1 - RAMP_FROM) * env.episode_length_buf[i].item() / RAMP_STEPS)
                F = force[i] * ramp
                data.xfrc_applied[body] = np.concatenate([F, np.cross(point[i] - data.xipos[body], F)]) if pushing[i] else 0.0
            refs, mask, starts = env.field.refs.numpy().copy(), env.field.mask.numpy().copy(), env.start.copy()
            before = len(env.episodes)
            observations, _, done, _ = env.step(torch.zeros(n, 6))
            for e in list(env.episodes)[before:]:
                i = e["env"]
                moved = e["T_world_obj"][:2, 3] - starts[i][:2, 3]
                p = planned[i]
                episodes.append(e | outcome(e["T_world_obj"], starts[i], refs[i][mask[i]])
                                | {"planned": bool(p.any()), "along_m": float(moved @ p), "across_m": float(moved @ [-p[1], p[0]])})
            state, cloud = env.state(), observations["cloud"].double().numpy()
            for i in np.flatnonzero(done.numpy()):
                env.data[i].xfrc_applied[:] = 0.0
                plan(i, state, cloud)
    finally:
        env.close()
    summary = {"command": vars(args)} | summarise(episodes[:args.episodes])
    print(json.dumps(summary, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
