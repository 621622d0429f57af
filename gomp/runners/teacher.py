"""Training the GOMP teacher: PPO (rsl-rl-lib's runner) on `GompEnv` with the paper's
hyperparameters and its two curricula (appendix, "Implementation and Training Details").

The teacher trains on the objects of the build's training split (`OUT/split.json`) that have
non-graspable resting poses. Every `save_interval` iterations the runner writes
`DIR/model_<it>.pt` (rsl_rl's checkpoint: networks, optimiser, iteration) and this module
writes `DIR/teacher.pt` (the policy alone, `export`), `DIR/curve.json` and `DIR/curve.png`
(success rate and mean return of the episodes that ended in each iteration); `--resume` continues from the newest checkpoint. TensorBoard logs and
rsl_rl's printed statistics (`train.log`) go to DIR as well.
"""

from __future__ import annotations

import contextlib
import json
import pickle
import re
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from rsl_rl.runners import OnPolicyRunner

from gomp.envs import GompEnv
from gomp.envs.gomp_env import PAPER_TIMESTEP, EnvConfig
from gomp.modules.point_model import POINT_WIDTHS, POINTS
from gomp_data.errors import ConfigError
from gomp_data.files import atomic_path, atomic_write_text
from gomp_data.shards import GraspSets

POLICY = "teacher.pt"
"""The policy alone, as `gomp eval --task teacher` and the student read it (`export`)."""
REST_SPEEDS = ((0.3, 1.2), (0.01, 0.1))
"""The velocity curriculum (m/s, rad/s): from → to (paper, curriculum table)."""
ACTION_SCALES = ((0.06, 0.1), (0.02, 0.03))
"""The action-scale curriculum (m, rad per unit action): from → to."""


@dataclass(frozen=True)
class TeacherConfig:
    envs: int = 64
    iterations: int = 5500
    """About 1 h 35 min at 64 environments on 2 cores (about 1 s an iteration, BENCHMARKS.md)."""
    velocity_start: int = 2000
    """Iteration at which the at-rest speeds start to tighten (the paper: a third of its
    15k); they reach the paper's at `velocity_start + ramp`."""
    action_start: int = 4000
    """Iteration at which the action scale starts to shrink (the action-scale stage)."""
    ramp: int = 500
    """Iterations each curriculum takes from its start to its end; 0: a step at the start (a run
    initialised from a policy trained at the final stage starts there with starts of 0)."""
    entropy_coef: float = 0.01
    """PPO's entropy bonus; the paper's is 0. With none, a run's policy std fell from 1.0 to 0.10
    in 1,355 iterations while no episode had succeeded (BENCHMARKS.md, issue 18): exploration
    stopped before the success bonus was ever seen. 0.01 is rsl_rl's own default."""
    init_std: float = 0.5
    """The policy's initial action std (in units of the action scale). At 1.0 the noise alone
    moves the hand as far as a full command: a reach-only check (state-only actor) ended its 150
    iterations 0.24 m from the object; at 0.5 with the adaptive schedule, 0.17 m (BENCHMARKS.md,
    issue 18, learning checks)."""
    schedule: str = "adaptive"
    """rsl_rl's learning-rate schedule: "adaptive" keeps the policy's KL per update near 0.01,
    starting from the paper's 3e-4; "fixed" is the paper's."""
    save_interval: int = 50
    mini_batches: int = 4
    learning_epochs: int = 8
    """PPO's passes over each rollout (the paper's 8). The paper's rollouts hold tens of thousands
    of samples; at 64 environments here one holds 640, and eight passes over them (32 Adam steps)
    move the policy's KL past rsl_rl's adaptive bound however small the rate, which holds the
    rate at its floor, 1e-5, and the update takes two thirds of an iteration. Two passes at 128
    environments kept the rate at 1e-4 to 3e-4 and ran 2.6 times the samples a second, learning the
    near pushes as fast per sample (BENCHMARKS.md, issue 18, check Y)."""
    critic_warmup: int = 0
    """Iterations at the start in which only the critic learns, the actor held: for a run whose
    actor starts from a policy (`init`), whose fresh critic's advantages would otherwise steer
    PPO's first updates away from what that policy does (BENCHMARKS.md, issue 18, check Z)."""
    seed: int = 0

    def __post_init__(self) -> None:
        if self.schedule not in ("fixed", "adaptive"):
            raise ConfigError(f"schedule={self.schedule!r}: choose fixed or adaptive")
        if self.learning_epochs < 1:
            raise ConfigError(f"learning_epochs={self.learning_epochs}: choose at least 1")
        if self.critic_warmup < 0:
            raise ConfigError(f"critic_warmup={self.critic_warmup}: choose 0 or more iterations")
        if self.ramp < 0:
            raise ConfigError(f"ramp={self.ramp}: choose 0 (a step) or more iterations")


def stage(iteration: int, config: TeacherConfig) -> tuple[tuple[float, float], tuple[float, float]]:
    """The curricula at an iteration: linear from each start over `ramp` iterations."""
    def between(pair, start: int) -> tuple[float, float]:
        t = float(np.clip((iteration - start) / config.ramp, 0.0, 1.0)) if config.ramp else float(iteration >= start)
        return tuple((1 - t) * a + t * b for a, b in zip(*pair))  # type: ignore[return-value]

    return between(REST_SPEEDS, config.velocity_start), between(ACTION_SCALES, config.action_start)


def goal_conditioned(env: dict) -> bool:
    """Whether a run's environment settings (`teacher.json`'s `env`) give the actor a target to
    read: the objectives "goal" and "nearest" (`EnvConfig.objective`)."""
    return env.get("objective", EnvConfig.objective) != "graspability"


def runner_config(config: TeacherConfig, goal: bool = False) -> dict:
    """rsl_rl's runner configuration: the paper's PPO (lr 3e-4, γ 0.99, λ 0.95, clip 0.3, value
    coefficient 4, 8 epochs unless `learning_epochs` says, 10-step rollouts), with an entropy bonus (`entropy_coef`), an
    adaptive learning rate (`schedule`) and a smaller initial std (`init_std`). The actor reads the point
    cloud; the critic reads the state and the privileged field (d̃, the nearest reference), which
    hold what the value needs, so it skips the cloud: half the update's cost on 2 cores. With
    `goal` the actor also reads the target's pose (a goal-conditioned baseline)."""
    mlp = {"hidden_dims": [256, 256, 128], "activation": "elu", "obs_normalization": True}
    return {
        "num_steps_per_env": 10, "save_interval": config.save_interval, "logger": "tensorboard",
        "obs_groups": {"actor": ["policy", "cloud"] + (["goal"] if goal else []), "critic": ["policy", "privileged"]},
        "algorithm": {"class_name": "PPO", "learning_rate": 3e-4, "gamma": 0.99, "lam": 0.95, "clip_param": 0.3,
                      "value_loss_coef": 4.0, "entropy_coef": config.entropy_coef, "num_learning_epochs": config.learning_epochs,
                      "num_mini_batches": config.mini_batches, "schedule": config.schedule, "desired_kl": 0.01,
                      "max_grad_norm": 1.0},
        "actor": mlp | {"class_name": "gomp.modules.point_model:PointCloudModel", "points": POINTS,
                        "point_widths": list(POINT_WIDTHS),
                        "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": config.init_std}},
        "critic": mlp | {"class_name": "MLPModel"},
    }


def run_settings(out: Path, config: TeacherConfig, objects: list[str] | None, env_config: dict,
                 resume: bool) -> tuple[TeacherConfig, list[str] | None, dict]:
    """The configuration, objects and environment settings to train with: the caller's, or with
    `resume` and a `teacher.json` in `out`, the run's own (its PPO settings, objects, starts, their
    perturbation, largest rise and drop region, episode length, robot, symmetry, approach) with only the iteration count from the caller, since a continued
    run must be the same run. Settings an older `teacher.json` lacks take today's defaults."""
    path = out / "teacher.json"
    if not (resume and path.exists()):
        return config, objects, env_config
    meta = json.loads(path.read_text())
    own = {"symmetric": EnvConfig.symmetric, "approach": EnvConfig.approach} | recorded_env(meta)  # a record from before these trained without
    return saved_config(meta, config), meta["training_objects"], env_config | own | training_starts(meta)


def recorded_env(meta: dict) -> dict:
    """A record's environment settings (`teacher.json`, a policy or student file). A record from
    before check Z3 (BENCHMARKS.md, issue 18) holds no physics step; it ran at the paper's."""
    return {"timestep": PAPER_TIMESTEP} | meta.get("env", {})


ENV_RECORDED = ("robot", "robot_site", "symmetric", "approach", "objective", "references", "tau", "lam", "hand_box")
"""The environment settings a policy is evaluated and distilled with as it trained (`teacher.json`'s
`env`, with the physics step, which `run_record` always records)."""
TRAINING_STARTS = ("starts", "perturbation", "max_rise", "drop_region", "episode_steps")
"""The environment settings that shape a training run's episodes, recorded in `teacher.json`
beside the robot. Distillation takes them (the student learns where the teacher is competent);
evaluation takes none of them: the paper's test starts from every non-graspable pose unless the
caller chooses other starts. What "non-graspable" means (`approach`) is the task's definition,
not a choice of training starts, so it is in `ENV_RECORDED`: a policy is tested on its own task."""


def training_starts(settings: dict) -> dict:
    """`TRAINING_STARTS` from `settings` (the caller's or a record's), `EnvConfig`'s defaults
    where it lacks them."""
    return {k: settings.get(k, getattr(EnvConfig, k)) for k in TRAINING_STARTS}


def saved_config(meta: dict, config):
    """A run's configuration as its record (`teacher.json`, `student.json`) saved it, with the
    iteration count of `config` (a dataclass of the same kind): settings an older record lacks
    take today's defaults."""
    known = {f.name for f in fields(config)}
    return type(config)(**({k: v for k, v in meta["config"].items() if k in known} | {"iterations": config.iterations}))


def latest_checkpoint(folder: Path) -> Path | None:
    found = [(int(m.group(1)), p) for p in folder.glob("model_*.pt") if (m := re.fullmatch(r"model_(\d+)\.pt", p.name))]
    return max(found)[1] if found else None


def train(sets: GraspSets, out: Path, config: TeacherConfig = TeacherConfig(), resume: bool = False,
          objects: list[str] | None = None, progress: Callable[[int, dict], None] | None = None,
          init: Path | None = None, **env_config) -> list[dict]:
    """Train (or, with `resume`, continue) the teacher into folder `out`; returns the curve. With
    `init` (a policy file or checkpoint, `read_policy`) a fresh run's actor starts from that
    policy's: its weights, observation normalisation (held, `hold_normalisation`) and action std
    (fine-tuning, or PPO from a behaviour-cloned actor); the critic starts fresh."""
    config, objects, env_config = run_settings(out, config, objects, env_config, resume)
    objects = objects or [i for i in sets.split().side("training") if i in sets.object_ids]
    if not objects:
        raise ConfigError(f"{sets.url}: no training object with references in its split")
    start = initialisation(out, resume, init)
    policy = starting_policy(out, resume, start, runner_config(config, goal_conditioned(env_config)))
    torch.manual_seed(config.seed)
    out.mkdir(parents=True, exist_ok=True)
    env = GompEnv(sets, config.envs, objects=objects, seed=config.seed, **env_config)
    try:
        with (out / "train.log").open("a") as log, contextlib.redirect_stdout(log):  # rsl_rl prints its statistics
            return _learn(env, sets, out, config, resume, progress, env_config, start, policy)
    finally:
        env.close()


def _learn(env: GompEnv, sets: GraspSets, out: Path, config: TeacherConfig, resume: bool,
           progress: Callable[[int, dict], None] | None, env_config: dict, start: dict, policy: dict | None) -> list[dict]:
    meta = run_record(sets, env, config, env_config) | start
    atomic_write_text(out / "teacher.json", json.dumps(meta, indent=2) + "\n")
    runner = OnPolicyRunner(env, runner_config(config, goal_conditioned(meta["env"])), log_dir=str(out), device="cpu")
    curve, done = resumed(runner, out, resume)
    if policy is not None and done == 0:
        start_from(runner, policy)
    if "initialised_from" in meta:
        hold_normalisation(runner.alg.get_policy())
    learnt = [p for p in runner.alg.get_policy().parameters() if p.requires_grad]  # not a std fixed by its configuration
    hold_actor(learnt, done < config.critic_warmup)
    env.set_stage(*stage(done, config))

    def after_iteration(runner: OnPolicyRunner, it: int, losses: dict, stats: dict) -> None:
        episodes = ended_episodes(env)
        point = {"iteration": it, "episodes": len(episodes), "rest_speeds": env.rest_speeds, "action_scale": env.action_scale,
                 **episode_statistics(episodes)}
        env.set_stage(*stage(it + 1, config))
        hold_actor(learnt, it + 1 < config.critic_warmup)
        record(point, curve, progress, lambda: (write_curve(curve, out), export(runner, env, meta, it, out / POLICY)),
               it % config.save_interval == 0 or it == config.iterations - 1)

    run_to(runner, config.iterations, done, after_iteration)
    write_curve(curve, out)
    return curve


def run_record(sets: GraspSets, env: GompEnv, config: TeacherConfig, env_config: dict) -> dict:
    """What `teacher.json` and a policy file record of a run: its configuration, environment
    settings, training starts and objects, the build's split and shards."""
    return {"task": "teacher", "graspsets": sets.url, "config": asdict(config),
            "env": {k: env_config[k] for k in ENV_RECORDED if k in env_config} | {"timestep": env.cfg.timestep},
            **training_starts(env_config), "split": sets.split().to_dict(),
            "training_objects": [o.object_id for o in env.objects], "left_out": env.left_out,
            "shards": {s["path"]: s["sha256"] for s in sets.shards}}


def initialisation(out: Path, resume: bool, init: Path | None) -> dict:
    """The record's `initialised_from`: the policy a fresh run's actor starts from (`init`), or
    with `resume` the run's own, so that a continued run keeps saying where it began."""
    path = out / "teacher.json"
    if resume and path.exists():
        return {k: v for k, v in json.loads(path.read_text()).items() if k == "initialised_from"}
    return {"initialised_from": str(Path(init).resolve())} if init else {}


def starting_policy(out: Path, resume: bool, start: dict, cfg: dict) -> dict | None:
    """The policy a run's actor starts from (`start`, `initialisation`), read and checked against
    this run's actor (`cfg`, `runner_config`) before anything is built or written, since the
    `teacher.json` a checkpoint is read with may be in `out`; None without one, or when the run
    continues from its own checkpoint. ConfigError when that actor reads other observations or is
    another network (its initial std may differ: the std is one of the weights loaded), or when
    `out` holds another run's checkpoints."""
    if not start or (resume and latest_checkpoint(out) is not None):
        return None
    path = Path(start["initialised_from"])
    if latest_checkpoint(out) is not None:
        raise ConfigError(f"{out}: holds a run's checkpoints; a run started from {path.name} needs a folder of its own")
    policy = read_policy(path)

    def network(actor_cfg: dict) -> dict:
        return {k: v for k, v in actor_cfg.items() if k != "distribution_cfg"}

    if policy["obs_groups"]["actor"] != cfg["obs_groups"]["actor"] or network(policy["actor_cfg"]) != network(cfg["actor"]):
        raise ConfigError(f"{path}: its actor ({policy['actor_cfg']['class_name']} on {policy['obs_groups']['actor']}) "
                          f"is not this run's ({cfg['actor']['class_name']} on {cfg['obs_groups']['actor']})")
    return policy | {"path": str(path)}


def start_from(runner: OnPolicyRunner, policy: dict) -> None:
    """The runner's actor set to `policy`'s (`starting_policy`); ConfigError when its weights do
    not fit this run's observations."""
    try:
        runner.alg.get_policy().load_state_dict(policy["actor_state_dict"])
    except RuntimeError as e:
        raise ConfigError(f"{policy['path']}: its actor does not fit this run's observations ({e})") from e


def hold_normalisation(actor: torch.nn.Module) -> None:
    """The actor's observation normalisation kept as it is: it is part of a policy a run starts
    from. Left running, the statistics of PPO's own rollouts replaced those of a cloned actor's
    demonstrations within 100 iterations, and that alone took the clone from 8 of 160 successes
    to none (BENCHMARKS.md, issue 18, check Z)."""
    actor.obs_normalizer.until = int(actor.obs_normalizer.count)


def hold_actor(learnt: list[torch.nn.Parameter], held: bool) -> None:
    """Whether the actor's learnt weights stay as they are in this iteration's update (the
    critic's warm-up); rsl_rl's adaptive rate does not move while the policy's KL is zero."""
    for parameter in learnt:
        parameter.requires_grad_(not held)


def resumed(runner: OnPolicyRunner, out: Path, resume: bool) -> tuple[list[dict], int]:
    """With `resume`, the newest checkpoint in `out` loaded and the curve up to it; the curve so
    far and the next iteration to run."""
    curve: list[dict] = []
    checkpoint = latest_checkpoint(out) if resume else None
    if checkpoint is not None:
        runner.load(str(checkpoint))
        if (out / "curve.json").exists():
            curve = [c for c in json.loads((out / "curve.json").read_text()) if c["iteration"] <= runner.current_learning_iteration]
    return curve, 0 if runner.current_learning_iteration is None else runner.current_learning_iteration + 1


def ended_episodes(env: GompEnv) -> list[dict]:
    """The episodes that ended since the last call (the environment's record, emptied)."""
    episodes = list(env.episodes)
    env.episodes.clear()
    return episodes


def record(point: dict, curve: list[dict], progress: Callable[[int, dict], None] | None, save: Callable[[], object],
           due: bool) -> None:
    """An iteration's point on the curve, saved when `due`, reported to `progress`."""
    curve.append(point)
    if due:
        save()
    if progress:
        progress(point["iteration"], point)


def run_to(runner: OnPolicyRunner, iterations: int, done: int, after_iteration) -> None:
    """rsl_rl's learning loop from iteration `done` to `iterations`, `after_iteration` called
    after each; a fresh run starts its environments at random episode lengths."""
    runner.iteration_callbacks.append(after_iteration)
    if done < iterations:
        runner.learn(iterations - done, init_at_random_ep_len=done == 0)


TURNED = 45.0
"""Degrees an object must turn in an episode to count as tipped (every training task needs ~90°)."""


def episode_statistics(episodes: list[dict]) -> dict:
    """What the episodes that ended in an iteration show of the learning and its exploration:
    success (of all, and of those that started where the task does, non-graspable), return,
    the shares that left the workspace and that tipped the object, the final distance of the
    hand to the object (None without episodes)."""
    def mean(values) -> float | None:
        return float(np.mean(values)) if len(values) else None

    task = [e["success"] for e in episodes if e["start"] == "non-graspable"]
    return {"success_rate": mean([e["success"] for e in episodes]), "task_success_rate": mean(task),
            "task_episodes": len(task), "mean_return": mean([e["return"] for e in episodes]),
            "off_table": mean([e["off_table"] for e in episodes]),
            "tipped": mean([e["turned_deg"] >= TURNED for e in episodes]),
            "final_reach_m": mean([e["final_reach_m"] for e in episodes])}


def export(runner: OnPolicyRunner, env: GompEnv, meta: dict, iteration: int, path: Path) -> None:
    """The actor's weights with its configuration, the training's record and the curricula's
    stage: a file without the optimiser or the critic, small enough to commit."""
    state = {k: v.detach().clone() for k, v in runner.alg.get_policy().state_dict().items()}
    with atomic_path(path, suffix=".pt") as partial:
        torch.save(policy_file(state, meta, iteration, env.rest_speeds, env.action_scale), partial)


def policy_file(actor_state: dict, meta: dict, iteration: int, rest_speeds, action_scale) -> dict:
    cfg = runner_config(TeacherConfig(**meta["config"]), goal_conditioned(meta.get("env", {})))
    return {"actor_state_dict": actor_state, "actor_cfg": cfg["actor"], "obs_groups": cfg["obs_groups"],
            "iteration": iteration, "rest_speeds": list(rest_speeds), "action_scale": list(action_scale), **meta}


def read_policy(path: Path) -> dict:
    """A policy file (`export`), or one of rsl_rl's `model_<it>.pt` read with the `teacher.json`
    beside it; ConfigError when it is neither."""
    try:
        data = torch.load(path, weights_only=False, map_location="cpu")
        if "actor_cfg" in data:
            missing = {"obs_groups", "actor_state_dict"} - set(data)
            if missing:
                raise KeyError(f"a policy file without {', '.join(sorted(missing))}")
        else:
            meta = json.loads((Path(path).parent / "teacher.json").read_text())
            speeds, scale = stage(int(data["iter"]), TeacherConfig(**meta["config"]))
            data = policy_file(data["actor_state_dict"], meta, int(data["iter"]), speeds, scale)
        return data | {"env": recorded_env(data)}
    except (OSError, EOFError, RuntimeError, KeyError, TypeError, ValueError, pickle.UnpicklingError) as e:
        raise ConfigError(f"{path}: not a teacher policy or checkpoint ({e})") from e


def write_curve(curve: list[dict], out: Path) -> None:
    """curve.json, and curve.png: success rate and mean return per iteration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    atomic_write_text(out / "curve.json", json.dumps(curve, indent=1) + "\n")
    points = [c for c in curve if c["episodes"]]
    iterations = [c["iteration"] for c in points]
    fig, (top, middle, bottom) = plt.subplots(3, 1, figsize=(6, 7), dpi=90, sharex=True)
    top.plot(iterations, _smoothed([c["success_rate"] for c in points]), label="success")
    task = [c for c in points if c.get("task_success_rate") is not None]
    if any(c["task_episodes"] < c["episodes"] for c in task):  # mixed starts: the task's own success beside all
        top.plot([c["iteration"] for c in task], _smoothed([c["task_success_rate"] for c in task]),
                 label="success from non-graspable starts")
    for key, label in (("tipped", f"turned ≥ {TURNED:.0f}°"), ("off_table", "off the workspace")):
        if all(key in c for c in points):  # curves from before these were recorded lack them
            top.plot(iterations, _smoothed([c[key] for c in points]), label=label)
    top.set_ylabel("share of episodes")
    top.legend(fontsize=7)
    middle.plot(iterations, _smoothed([c["mean_return"] for c in points]))
    middle.set_ylabel("mean return")
    if all("final_reach_m" in c for c in points):
        bottom.plot(iterations, _smoothed([c["final_reach_m"] for c in points]))
    bottom.set_ylabel("final hand–object (m)")
    bottom.set_xlabel("iteration")
    top.set_title(f"GOMP teacher: episodes ended in each iteration (mean over {SMOOTHING})", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "curve.png")
    plt.close(fig)


SMOOTHING = 25
"""Iterations averaged in the curve's picture: a few episodes end in each at 64 environments."""


def _smoothed(values: list[float]) -> np.ndarray:
    """The trailing mean over SMOOTHING points (fewer at the start), one per value."""
    total = np.concatenate([[0.0], np.cumsum(np.asarray(values, dtype=float))])
    index = np.arange(1, len(values) + 1)
    start = np.maximum(index - SMOOTHING, 0)
    return (total[index] - total[start]) / (index - start)
