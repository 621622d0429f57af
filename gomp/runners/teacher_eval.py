"""Evaluating a teacher as the paper's Table 1 does, in simulation: from non-graspable resting
poses, the success rate (within 5 cm and 15° of any reference and at rest below the paper's
0.01 m/s and 0.1 rad/s), the average time to success and the final d̄, per object and for the
objects it trained on (seen) and the others (unseen).

Each object's `episodes` are spread over its environments, each running exactly its share from
its own resets, so that quick episodes are not over-counted. The policy acts with its mean
action. Episodes that MuJoCo found unstable are set apart (listed, not counted). The first episode of each object is also kept as frames for
a picture strip (`rows` for `gomp_data.render.render_episodes`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from rsl_rl.utils import resolve_class
from tensordict import TensorDict

from gomp.envs import GompEnv
from gomp.runners.teacher import REST_SPEEDS
from gomp_data.gripper import TCP_Z
from gomp_data.shards import GraspSets

FRAME_EVERY = 30
"""Control steps between the strip's frames (3 s)."""


@dataclass(frozen=True)
class EvalConfig:
    episodes: int = 20
    """Per object."""
    envs_per_object: int = 4
    seed: int = 0


def build_actor(policy: dict, obs: TensorDict) -> torch.nn.Module:
    """The policy's actor, rebuilt from its configuration on observations shaped as `obs`."""
    actor_class, actor_cfg = resolve_class(dict(policy["actor_cfg"]))
    actor = actor_class(obs, policy["obs_groups"], "actor", 6, **actor_cfg)
    actor.load_state_dict(policy["actor_state_dict"])
    return actor.eval()


def evaluate(policy: dict, sets: GraspSets, objects: list[str], config: EvalConfig = EvalConfig(),
             progress=None, build=build_actor, **env_config) -> tuple[dict, list[tuple]]:
    """The report (overall, seen, unseen, per object, every episode) and the strip's rows, in
    environments with the robot and physics step of the policy's training (`env_config` overriding);
    `progress(done, total)` after each episode, the total without the objects left out. `build`
    makes the acting network from the policy file and the observations (the student's, for
    Table 1's student row)."""
    env = GompEnv(sets, len(objects) * config.envs_per_object, objects=objects, seed=config.seed,
                  **(policy.get("env", {}) | env_config))
    try:
        env.set_stage(REST_SPEEDS[1], tuple(policy["action_scale"]))
        actor = build(policy, env.get_observations())
        episodes, films = _run(env, actor, quotas(env, config.episodes), progress)
        rows = [(o.object_id, films[i]["hulls"], films[i]["frames"]) for i, o in enumerate(env.objects)]
        left_out = env.left_out
    finally:
        env.close()
    seen = set(policy.get("training_objects", []))
    unstable = [e for e in episodes if e["unstable"]]
    episodes = [e for e in episodes if not e["unstable"]]
    report = {"checkpoint_iteration": policy["iteration"], "graspsets": sets.url, "control_period_s": env.cfg.control_period,
              **episode_settings(env), "episodes_per_object": config.episodes, "left_out": left_out, "unstable_episodes": unstable,
              "overall": summary(episodes, env.cfg.control_period),
              "seen": summary([e for e in episodes if e["object_id"] in seen], env.cfg.control_period),
              "unseen": summary([e for e in episodes if e["object_id"] not in seen], env.cfg.control_period),
              "objects": {o: summary([e for e in episodes if e["object_id"] == o], env.cfg.control_period) | {"seen": o in seen}
                          for o in sorted({e["object_id"] for e in episodes})},
              "episodes": episodes}
    return report, rows


def episode_settings(env: GompEnv) -> dict:
    """What an evaluation's episodes started from and were scored against, and the physics step
    they ran at, for its report, and with partial clouds whether the arm was in them."""
    return ({k: getattr(env.cfg, k) for k in ("starts", "approach", "perturbation", "max_rise", "drop_region", "symmetric",
                                               "timestep")}
            | ({"arm_occlusion": env.cfg.arm_occlusion} if env.cfg.partial_cloud else {}))


def quotas(env: GompEnv, episodes: int) -> np.ndarray:
    """Episodes each environment runs so that each object gets `episodes` in all, spread over
    its environments (environment i holds object i mod n)."""
    n = len(env.objects)
    index = np.arange(env.num_envs)
    per_object = np.bincount(index % n, minlength=n)
    rank = index // n
    return episodes // per_object[index % n] + (rank < episodes % per_object[index % n])


def _run(env: GompEnv, actor, quota: np.ndarray, progress) -> tuple[list[dict], dict[int, list]]:
    """Step until every environment finished its quota of episodes; the first environment of each
    object (environment i < number of objects) films its first episode, every FRAME_EVERY
    steps and at its end, with the object's hulls at that episode's scale."""
    count = np.zeros(env.num_envs, dtype=int)
    kept: list[dict] = []
    films = {i: {"hulls": [h.copy().apply_scale(env.physics[i].scale) for h in env.slot[i].scene.obj.hulls], "frames": []}
             for i in range(len(env.objects))}
    filming = set(films)
    obs = env.get_observations()
    while (count < quota).any():
        due = [i for i in filming if env.episode_length_buf[i] % FRAME_EVERY == 0]
        state = env.state() if due else None
        for i in due:
            seconds = int(env.episode_length_buf[i]) * env.cfg.control_period
            films[i]["frames"].append((state["T_obj"][i], _hand(state["T_tcp"][i]), f"{seconds:.0f} s"))
        with torch.no_grad():  # not inference mode: a recurrent actor's memory is zeroed in place at a reset
            obs, _, done, _ = env.step(actor(obs))
        actor.reset(done)
        for episode in env.episodes:
            i = episode["env"]
            T_world_obj, T_world_tcp = episode.pop("T_world_obj"), episode.pop("T_world_tcp")
            if count[i] < quota[i]:
                kept.append(episode)
                count[i] += 1
                if progress:
                    progress(int(count.sum()), int(quota.sum()))
            if i in filming:
                filming.discard(i)
                outcome = ("unstable" if episode["unstable"] else "success" if episode["success"]
                           else f"d̄ {episode['final_dbar']:.2f}")
                films[i]["frames"].append((T_world_obj, _hand(T_world_tcp),
                                           f"{episode['steps'] * env.cfg.control_period:.0f} s, {outcome}"))
        env.episodes.clear()
    return kept, films


def _hand(T_world_tcp: np.ndarray) -> np.ndarray:
    """The hand's gripper frame (DESIGN.md) from the TCP's: TCP_Z back along the approach axis."""
    hand = T_world_tcp.copy()
    hand[:3, 3] -= TCP_Z * hand[:3, 2]
    return hand


def summary(episodes: list[dict], control_period: float) -> dict:
    """success_rate, average_time_s (of the successes; null without one), final_dbar (mean)."""
    if not episodes:
        return {"episodes": 0, "success_rate": None, "average_time_s": None, "final_dbar": None}
    times = [e["steps"] * control_period for e in episodes if e["success"]]
    return {"episodes": len(episodes), "success_rate": float(np.mean([e["success"] for e in episodes])),
            "average_time_s": float(np.mean(times)) if times else None,
            "final_dbar": float(np.mean([e["final_dbar"] for e in episodes]))}
