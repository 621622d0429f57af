"""The closed loop (paper §4.5 and Table 2, in simulation): the student manipulates until its own
graspability says stop, then the predicted grasp is executed from the top.

Each episode starts from a non-graspable resting pose (or the caller's starts), at the objects'
own scale (the grasp trial's). Every step the student acts on its partial cloud and predicts d̄ and a grasp; when
max(d̄ over the last K steps) < ε (`gomp.field.StoppingRule`) the episode stops there: the pose
counts as a manipulation success when it is within the paper's tolerances of any reference and
at rest, and the predicted grasp is tried in the library's top-down re-grasp trial (open
gripper clear of the object, close, lift, fingertips above the table). An episode that leaves
the workspace or reaches 300 steps without stopping fails both. Beside it, the direct grasp: the
student's first prediction tried at the initial pose, without manipulation. With `refine` the
grasp tried at a stop is first refined by the SE(3)-diffusion sampler on the partial cloud
(`gomp.modules.grasp_refinement`), and the direct grasp is tried both as predicted and refined
(`direct_grasp_refined_success_rate`: the baseline with the same grasping). Reported per object,
seen and unseen: `success_rate` (manipulation), `grasp_success_after_stop`,
`total_success_rate`, `direct_grasp_success_rate`, `average_time_s` (to a stop that grasped).
"""

from __future__ import annotations

import pickle
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from rsl_rl.utils import resolve_class

from gomp.envs import GompEnv
from gomp.field import EPSILON, WINDOW, StoppingRule, is_success
from gomp.modules.grasp_refinement import GraspRefiner, RefineConfig
from gomp.modules.graspability import grasp_poses
from gomp.runners.teacher import REST_SPEEDS, recorded_env
from gomp.runners.teacher_eval import EvalConfig, episode_settings, quotas
from gomp.runners.teacher_eval import evaluate as teacher_evaluate
from gomp_data.errors import ConfigError
from gomp_data.shards import GraspSets
from gomp_data.sim import RegraspParams, TopDownRegrasp


@dataclass(frozen=True)
class LoopConfig:
    episodes: int = 20
    """Per object."""
    envs_per_object: int = 4
    epsilon: float | None = None
    """ε of the stopping rule; None: the student's own (`gomp.runners.stopping_choice`, in its
    checkpoint), or `gomp.field`'s default for a student without one."""
    window: int | None = None
    """K, likewise."""
    refine: RefineConfig | None = None
    """Refine the grasp at a stop with the sampler (None: execute the prediction, as the paper does)."""
    seed: int = 0


def read_student(path: Path) -> dict:
    """A student file (`gomp.runners.student.export`); ConfigError when it is not one."""
    try:
        data = torch.load(path, weights_only=False, map_location="cpu")
    except (OSError, EOFError, RuntimeError, pickle.UnpicklingError) as e:
        raise ConfigError(f"{path}: not a student file ({e})") from e
    if not isinstance(data, dict) or not {"student_state_dict", "student_cfg"} <= set(data):
        raise ConfigError(f"{path}: not a student file (DIR/student.pt of gomp train --task student)")
    return data | {"env": recorded_env(data)}


def cameras(student: dict) -> dict:
    """The partial clouds a student record's policy saw: with the arm in them or not (a student
    from before the arm's occlusion saw past the arm)."""
    return {"partial_cloud": True, "arm_occlusion": student.get("env", {}).get("arm_occlusion", False)}


def build_student(student: dict, obs) -> torch.nn.Module:
    model_class, cfg = resolve_class(dict(student["student_cfg"]))
    model = model_class(obs, student["obs_groups"], "student", 6, **cfg)
    model.load_state_dict(student["student_state_dict"])
    return model.eval()


def evaluate_manipulation(student: dict, sets: GraspSets, objects: list[str], config: EvalConfig = EvalConfig(),
                          progress=None, **env_config) -> tuple[dict, list[tuple]]:
    """The student evaluated as the teacher is (the paper's Table 1 student row): episodes end at
    a success, with no stopping rule and no grasp; `teacher_eval.evaluate`'s report and strip."""
    return teacher_evaluate(student, sets, objects, config, progress, build_student, **(cameras(student) | env_config))


def evaluate(student: dict, sets: GraspSets, objects: list[str], config: LoopConfig = LoopConfig(), progress=None,
             **env_config) -> dict:
    """The report: overall, seen, unseen, per object, every episode, with ε and K, in environments
    with the student's robot and settings, from non-graspable starts unless `env_config` says
    otherwise; `progress(done, total)` as episodes end, the total without the objects left out."""
    own = student.get("stopping") or {"epsilon": EPSILON, "window": WINDOW}
    config = replace(config, epsilon=own["epsilon"] if config.epsilon is None else config.epsilon,
                     window=own["window"] if config.window is None else config.window)
    # the sampler first: a file that is not one fails before the initial states are drawn
    refiner = GraspRefiner(config.refine, RegraspParams.from_build(sets.manifest["build"]).clearance) if config.refine else None
    env = loop_env(student, sets, objects, config.envs_per_object, config.seed, env_config)
    try:
        trials = grasp_trials(env, sets)
        episodes = _run(env, build_student(student, env.get_observations()), trials, quotas(env, config.episodes), config,
                        progress, refiner)
        left_out, settings = env.left_out, episode_settings(env)
    finally:
        env.close()
    seen = set(student.get("training_objects", []))
    period = env.cfg.control_period
    return {"checkpoint_iteration": student["iteration"], "graspsets": sets.url, "epsilon": config.epsilon,
            "window": config.window, "stopping_chosen_on": {k: own.get(k) for k in ("objects", "starts", "perturbation", "approach")},
            "refine": asdict(config.refine) if config.refine else None, **settings,
            "episodes_per_object": config.episodes, "left_out": left_out,
            "overall": summary(episodes, period), "seen": summary([e for e in episodes if e["object_id"] in seen], period),
            "unseen": summary([e for e in episodes if e["object_id"] not in seen], period),
            "objects": {o: summary([e for e in episodes if e["object_id"] == o], period) | {"seen": o in seen}
                        for o in sorted({e["object_id"] for e in episodes})},
            "episodes": episodes}


def loop_env(student: dict, sets: GraspSets, objects: list[str], envs_per_object: int, seed: int, env_config: dict) -> GompEnv:
    """The closed loop's environments: the student's robot and settings (`env_config` overriding),
    its partial clouds (`cameras`), the objects at their own scale (the grasp trial's), no end at a
    success (the stopping rule ends an episode), the last curriculum stage."""
    env = GompEnv(sets, len(objects) * envs_per_object, objects=objects, seed=seed, end_at_success=False, scales=(1.0,),
                  **(student.get("env", {}) | cameras(student) | env_config))
    env.set_stage(REST_SPEEDS[1], tuple(student["action_scale"]))
    return env


def grasp_trials(env: GompEnv, sets: GraspSets) -> dict[str, TopDownRegrasp]:
    """The build's top-down re-grasp trial for each of the environments' objects."""
    params = RegraspParams.from_build(sets.manifest["build"])
    return {o.object_id: TopDownRegrasp(o.scene.obj, params) for o in env.objects}


def _run(env: GompEnv, model, trials: dict[str, TopDownRegrasp], quota: np.ndarray, config: LoopConfig, progress,
         refiner: GraspRefiner | None = None) -> list[dict]:
    """Step every environment until it has run its quota of episodes."""
    n = env.num_envs
    rule = StoppingRule(n, config.window, config.epsilon)
    count, started = np.zeros(n, dtype=int), np.ones(n, dtype=bool)
    direct, direct_refined = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)

    def baseline(i: int) -> dict:
        """The direct grasp refined, beside the predicted one, where the loop refines."""
        return {"direct_grasp_refined_success": bool(direct_refined[i])} if refiner is not None else {}

    def refined(ids: np.ndarray, grasps: np.ndarray) -> np.ndarray:
        """`grasps` with those of environments `ids` refined on their partial clouds."""
        out = grasps.copy()
        out[ids] = np.stack([refiner(obs["partial"][i].numpy(), grasps[i]) for i in ids])
        return out

    kept: list[dict] = []
    obs = env.get_observations()
    model.reset()
    while (count < quota).any():
        with torch.no_grad():  # not inference mode: the memory of finished episodes is zeroed in place
            actions = model(obs)
        dbar, grasps = model.graspability["dbar"], grasp_poses(model.graspability)
        state = env.state()
        poses = state["T_obj"]
        if started.any():  # the direct grasp, at each new episode's first view
            first = np.flatnonzero(started & (count < quota))  # not those done with their quota
            direct[first] = _try(trials, env, first, poses, grasps)
            if refiner is not None:
                direct_refined[first] = _try(trials, env, first, poses, refined(first, grasps))
            started[:] = False
        stop = (rule.update(dbar) & torch.from_numpy(count < quota)).numpy()
        ended = np.flatnonzero(stop)
        if len(ended):
            if refiner is not None:
                grasps = refined(ended, grasps)
            at_rest = is_success(torch.from_numpy(poses[ended]), env.field.refs[ended], *(
                torch.from_numpy(np.linalg.norm(state[k][ended], axis=1)) for k in ("linvel", "angvel")), env.field.mask[ended])
            held = _try(trials, env, ended, poses, grasps)
            for j, i in enumerate(ended):
                kept.append(_episode(env, i, True, bool(at_rest[j]), bool(held[j]), bool(direct[i]), int(env.episode_length_buf[i]))
                            | baseline(i) | {"T_world_grasp": grasps[i].tolist()})
            actions[torch.from_numpy(stop)] = 0.0  # reset below: this step's action is not theirs
        obs, _, done, _ = env.step(actions)
        for episode in env.episodes:  # left the workspace, timed out or blew up without stopping
            i = episode["env"]
            if count[i] < quota[i] and not stop[i]:
                kept.append(_episode(env, i, False, False, False, bool(direct[i]), episode["steps"]) | baseline(i)
                            | {"unstable": episode["unstable"]})
        env.episodes.clear()
        finished = stop | done.numpy()
        count += finished & (count < quota)
        if len(ended):
            env.reset_envs(ended)
            obs = env.get_observations()
        if finished.any():
            model.reset(torch.from_numpy(finished))
            rule.reset(torch.from_numpy(np.flatnonzero(finished)))
            started |= finished
            if progress:
                progress(int(count.sum()), int(quota.sum()))
    return [e for e in kept if not e.get("unstable")]


def _try(trials: dict[str, TopDownRegrasp], env: GompEnv, ids: np.ndarray, poses: np.ndarray, grasps: np.ndarray) -> np.ndarray:
    """Whether each environment's predicted grasp holds its object at its pose."""
    return try_grasps(trials, [env.slot[i].object_id for i in ids], poses[ids], grasps[ids])


def try_grasps(trials: dict[str, TopDownRegrasp], object_ids: list[str], poses: np.ndarray, grasps: np.ndarray) -> np.ndarray:
    """Whether each grasp (world frame) holds its object at its pose: the trial, one batch per object."""
    held = np.zeros(len(object_ids), dtype=bool)
    for object_id, trial in trials.items():
        mine = np.array([o == object_id for o in object_ids])
        if mine.any():
            held[mine] = trial.run(poses[mine], grasps[mine])[1]
    return held


def _episode(env: GompEnv, i: int, stopped: bool, manipulated: bool, grasped: bool, direct: bool, steps: int) -> dict:
    return {"env": int(i), "object_id": env.slot[i].object_id, "stopped": stopped, "manipulation_success": manipulated,
            "grasp_success": grasped, "direct_grasp_success": direct, "steps": steps}


def summary(episodes: list[dict], control_period: float) -> dict:
    """The paper's Table 2 columns over these episodes, with the direct grasp beside them."""
    if not episodes:
        return {"episodes": 0, "success_rate": None, "grasp_success_after_stop": None, "total_success_rate": None,
                "direct_grasp_success_rate": None, "average_time_s": None}
    stopped = [e for e in episodes if e["stopped"]]
    times = [e["steps"] * control_period for e in episodes if e["grasp_success"]]
    return {"episodes": len(episodes), "stopped": len(stopped),
            "success_rate": float(np.mean([e["manipulation_success"] for e in episodes])),
            "grasp_success_after_stop": float(np.mean([e["grasp_success"] for e in stopped])) if stopped else None,
            "total_success_rate": float(np.mean([e["grasp_success"] for e in episodes])),
            "direct_grasp_success_rate": float(np.mean([e["direct_grasp_success"] for e in episodes])),
            "average_time_s": float(np.mean(times)) if times else None} | (
        {"direct_grasp_refined_success_rate": float(np.mean([e["direct_grasp_refined_success"] for e in episodes]))}
        if "direct_grasp_refined_success" in episodes[0] else {})
