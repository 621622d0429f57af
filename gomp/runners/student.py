"""Distilling the GOMP student from a teacher (paper §4.5, appendix "Training Pipeline",
"Optimization"): online, the student acting in `GompEnv` on partial clouds and the teacher
labelling every step, through rsl-rl-lib's distillation runner.

`GompDistillation` is rsl_rl's `Distillation` with the paper's loss: the behaviour term (MSE to
the teacher's action) plus the graspability heads' (100·Huber(d̄) + 100·MSE(grasp position) +
10·MSE(6D rotation)) against the environment's `graspability` group, the nearest reference's
grasp moved with the object. The environments run with the teacher's robot, at the curricula's
last stage (the paper's at-rest speeds, the teacher's last action scale), with the same
randomisation. DIR gets rsl_rl's checkpoints (`model_<it>.pt`), `student.json`, TensorBoard
logs, `train.log`, the loss curve and `student.pt` (the student alone); `--resume` continues.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from rsl_rl.algorithms import Distillation
from rsl_rl.runners import DistillationRunner

from gomp.envs import GompEnv
from gomp.field import EPSILON, WINDOW
from gomp.modules.student import student_loss
from gomp.runners.stopping_choice import ChoiceConfig, choose_stopping
from gomp.runners.student_eval import cameras
from gomp.runners.teacher import (REST_SPEEDS, TRAINING_STARTS, ended_episodes, read_policy, record, resumed, run_to,
                                  saved_config, training_starts)
from gomp_data.errors import ConfigError
from gomp_data.files import atomic_path, atomic_write_text
from gomp_data.plots import plot_losses
from gomp_data.shards import GraspSets

POLICY = "student.pt"
STUDENT_GROUPS = ["proprio", "partial"]
"""What the student sees: its own joints, hand and last action, and the cameras' partial cloud."""


@dataclass(frozen=True)
class StudentConfig:
    envs: int = 64
    iterations: int = 3000
    learning_rate: float = 1e-3
    gradient_length: int = 10
    """Steps of truncated backpropagation through time: one rollout of `num_steps_per_env`."""
    save_interval: int = 50
    seed: int = 0


def field_targets(graspability: torch.Tensor) -> dict[str, torch.Tensor]:
    """The environment's `graspability` group [B, 10] as the heads' targets."""
    return {"dbar": graspability[:, 0], "position": graspability[:, 1:4], "rotation6d": graspability[:, 4:]}


class GompDistillation(Distillation):
    """rsl_rl's distillation (one rollout, truncated backpropagation through the student's GRU)
    with the paper's loss in place of the behaviour loss alone."""

    def update(self) -> tuple[dict[str, float], dict[str, float]]:
        self.num_updates += 1
        sums: dict[str, float] = {}
        loss, count = 0.0, 0
        for _ in range(self.num_learning_epochs):
            self.student.reset(hidden_state=self.last_student_hidden_state)
            self.student.detach_hidden_state()
            for batch in self.storage.generator():
                actions = self.student(batch.observations)
                step, parts = student_loss(actions, self.student.graspability, batch.privileged_actions,
                                           field_targets(batch.observations["graspability"]))
                loss = loss + step
                sums = {k: sums.get(k, 0.0) + v for k, v in parts.items()}
                count += 1
                if count % self.gradient_length == 0:
                    self.optimizer.zero_grad()
                    loss.backward()
                    if self.max_grad_norm:
                        torch.nn.utils.clip_grad_norm_(self.student.parameters(), self.max_grad_norm)
                    self.optimizer.step()
                    self.student.detach_hidden_state()
                    loss = 0.0
                self.student.reset(batch.dones.view(-1))
                self.student.detach_hidden_state(batch.dones.view(-1))
        self.last_student_hidden_state = self.student.get_hidden_state()
        self.student.detach_hidden_state()
        self.student.update_normalization(self.storage.observations.flatten(0, 1))
        self.storage.clear()
        stats = {"Optimizer/learning_rate": self.learning_rate, "Model/mean_policy_std": self.student.output_std.mean().item()}
        return {k: v / count for k, v in sums.items()}, stats


def runner_config(config: StudentConfig, teacher: dict) -> dict:
    """rsl_rl's distillation runner configuration: the student of `gomp.modules.student`, the
    teacher as its policy file describes it."""
    return {
        "num_steps_per_env": config.gradient_length, "save_interval": config.save_interval, "logger": "tensorboard",
        "obs_groups": {"student": STUDENT_GROUPS, "teacher": teacher["obs_groups"]["actor"]},
        "algorithm": {"class_name": "gomp.runners.student:GompDistillation", "num_learning_epochs": 1,
                      "gradient_length": config.gradient_length, "learning_rate": config.learning_rate, "max_grad_norm": 1.0},
        "student": {"class_name": "gomp.modules.student:StudentModel",
                    "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 0.1}},
        "teacher": dict(teacher["actor_cfg"]),
    }


def train(sets: GraspSets, out: Path, teacher_path: Path, config: StudentConfig = StudentConfig(), resume: bool = False,
          progress: Callable[[int, dict], None] | None = None, choice: ChoiceConfig = ChoiceConfig(),
          **env_config) -> list[dict]:
    """Distil (or, with `resume`, continue distilling) the teacher at `teacher_path` into a
    student in folder `out`, on the objects and starts the teacher trained on (where it acts as
    it learnt to; `env_config` overrides them); returns the curve.
    With `resume`, the run's own configuration, starts and cameras (`student.json`) hold, only
    `iterations` from `config`."""
    saved = out / "student.json"
    teacher = read_policy(teacher_path)
    starts = training_starts(teacher)
    if resume and saved.exists():  # a continued run is the same run: its own settings, only the iterations new
        record = json.loads(saved.read_text())
        config, starts = saved_config(record, config), training_starts(record)  # a record without them: the defaults it ran
        env_config = env_config | {"arm_occlusion": cameras(record)["arm_occlusion"]}  # and the cameras it trained with
    objects = [i for i in teacher["training_objects"] if i in sets.object_ids]
    if not objects:
        raise ConfigError(f"{sets.url}: none of the teacher's training objects ({', '.join(teacher['training_objects'])})")
    torch.manual_seed(config.seed)
    out.mkdir(parents=True, exist_ok=True)
    env = GompEnv(sets, config.envs, objects=objects, seed=config.seed, partial_cloud=True,
                  **(starts | teacher.get("env", {}) | env_config))
    env.set_stage(REST_SPEEDS[1], tuple(teacher["action_scale"]))
    try:
        with (out / "train.log").open("a") as log, contextlib.redirect_stdout(log):  # rsl_rl prints its statistics
            return _learn(env, sets, out, teacher, config, resume, progress, choice, env_config)
    finally:
        env.close()


def _learn(env: GompEnv, sets: GraspSets, out: Path, teacher: dict, config: StudentConfig, resume: bool,
           progress: Callable[[int, dict], None] | None, choice: ChoiceConfig, env_config: dict) -> list[dict]:
    meta = {"task": "student", "graspsets": sets.url, "config": asdict(config),
            "env": teacher.get("env", {}) | {"arm_occlusion": env.cfg.arm_occlusion, "timestep": env.cfg.timestep},
            "teacher": {"iteration": teacher["iteration"], "graspsets": teacher["graspsets"]},
            **{k: getattr(env.cfg, k) for k in TRAINING_STARTS},
            "split": sets.split().to_dict(), "training_objects": [o.object_id for o in env.objects],
            "action_scale": list(env.action_scale), "shards": {s["path"]: s["sha256"] for s in sets.shards}}
    atomic_write_text(out / "student.json", json.dumps(meta, indent=2) + "\n")
    cfg = runner_config(config, teacher)
    runner = DistillationRunner(env, cfg, log_dir=str(out), device="cpu")
    runner.alg.teacher.load_state_dict(teacher["actor_state_dict"])
    runner.alg.teacher_loaded = True
    curve, done = resumed(runner, out, resume)

    def after_iteration(runner: DistillationRunner, it: int, losses: dict, stats: dict) -> None:
        episodes = ended_episodes(env)
        point = {"iteration": it, "episodes": len(episodes), **losses,
                 "success_rate": float(np.mean([e["success"] for e in episodes])) if episodes else None}
        record(point, curve, progress, lambda: (write_curve(curve, out), export(runner, cfg, meta, it, out / POLICY)),
               it % config.save_interval == 0 or it == config.iterations - 1)

    run_to(runner, config.iterations, done, after_iteration)
    write_curve(curve, out)
    meta["stopping"] = chosen_stopping(runner.alg.get_policy(), sets, meta, choice, env_config)
    atomic_write_text(out / "student.json", json.dumps(meta, indent=2) + "\n")
    export(runner, cfg, meta, config.iterations - 1, out / POLICY)
    return curve


def chosen_stopping(model, sets: GraspSets, meta: dict, choice: ChoiceConfig, env_config: dict) -> dict:
    """ε and K for the trained student (`gomp.runners.stopping_choice`), on the build's validation
    objects it did not train on, from the starts it trained on (`env_config` overriding), or on
    its training objects where there are none. Where neither has a start to run, `gomp.field`'s
    defaults with the reason: a finished training is not lost to its last step."""
    validation = [o for o in sets.split().side("validation") if o in sets.object_ids and o not in meta["training_objects"]]
    starts = {k: v for k, v in training_starts(meta).items() if k != "episode_steps"}  # the loop runs the paper's 300 steps
    model.eval()
    try:
        for objects in ([validation] if validation else []) + [meta["training_objects"]]:
            try:
                return choose_stopping(model, sets, objects, meta, choice, **(starts | env_config))
            except ValueError as e:  # no start on these objects, or no episode to choose from
                reason = str(e)
        return {"epsilon": EPSILON, "window": WINDOW, "chosen": False, "why": reason}
    finally:
        model.train()


def export(runner: DistillationRunner, cfg: dict, meta: dict, iteration: int, path: Path) -> None:
    """The student's weights with its configuration and the training's record."""
    state = {k: v.detach().clone() for k, v in runner.alg.get_policy().state_dict().items()}
    with atomic_path(path, suffix=".pt") as partial:
        torch.save({"student_state_dict": state, "student_cfg": cfg["student"], "obs_groups": cfg["obs_groups"],
                    "iteration": iteration, **meta}, partial)


def write_curve(curve: list[dict], out: Path) -> None:
    """curve.json, and curve.png: the loss parts per iteration."""
    atomic_write_text(out / "curve.json", json.dumps(curve, indent=1) + "\n")
    history = {k: [c[k] for c in curve] for k in ("action", "distance", "position", "rotation") if curve and k in curve[0]}
    plot_losses(history, out / "curve.png", "distillation: MSE(action), Huber(d̄), MSE(position), MSE(6D)", "iteration",
                [c["iteration"] for c in curve])
