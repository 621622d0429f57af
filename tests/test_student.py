"""The student's network (as rsl_rl's distillation calls it), the paper's distillation loss on
hand-made batches, and a short distillation run that checkpoints and resumes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from dataclasses import asdict, replace

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation
from tensordict import TensorDict

from gomp.envs.initial import InitialParams
from gomp.modules.grasp_refinement import GraspRefiner, RefineConfig
from gomp.modules.graspability import targets
from gomp.modules.student import StudentModel, student_loss
from gomp.envs import GompEnv
from gomp.runners.student import StudentConfig, train
from gomp.runners.student_eval import LoopConfig, _run, loop_env
from gomp.field import EPSILON, WINDOW
from gomp.runners.stopping_choice import EPSILONS, WINDOWS, Trace, stop_steps
from gomp.runners.teacher import TeacherConfig, read_policy, train as teacher_train
from gomp_data import shards
from gomp_data.sim import RegraspParams, TopDownRegrasp

GROUPS = {"student": ["proprio", "partial"]}
ENV = dict(episode_steps=12, initial=InitialParams(drops=32, grasps_tried=8))
GOMP = str(Path(sys.executable).with_name("gomp"))
GAUSSIAN = {"class_name": "GaussianDistribution", "init_std": 1.0}


def field_targets(batch: int, seed: int = 0) -> dict[str, torch.Tensor]:
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (batch, 1, 1))
    T[:, :3, :3] = Rotation.random(batch, random_state=seed).as_matrix()
    T[:, :3, 3] = rng.uniform(-0.1, 0.1, (batch, 3)) + (0.5, 0.0, 0.1)
    return targets(rng.uniform(0, 2, batch), T)


def observations(batch: int, seed: int = 0) -> TensorDict:
    generator = torch.Generator().manual_seed(seed)
    clouds = torch.rand(batch, 512, 3, generator=generator) * 0.1 + torch.tensor([0.5, 0.0, 0.05])
    return TensorDict({"proprio": torch.randn(batch, 22, generator=generator), "partial": clouds}, batch_size=[batch])


def test_the_loss_weighs_each_part_as_the_paper_does():
    target = field_targets(12)
    teacher = torch.rand(12, 6) * 2 - 1
    assert student_loss(teacher.clone(), {k: v.clone() for k, v in target.items()}, teacher, target)[0] == 0.0
    off = {"dbar": target["dbar"] + 0.5, "position": target["position"] + 0.01,
           "rotation6d": -target["rotation6d"]}  # the same grasp turned half about its approach axis
    total, parts = student_loss(teacher + 0.1, off, teacher, target)
    assert parts["action"] == pytest.approx(0.01, rel=1e-4) and parts["distance"] == pytest.approx(0.125, rel=1e-4)
    assert parts["position"] == pytest.approx(1e-4, rel=1e-3) and parts["rotation"] == pytest.approx(0.0, abs=1e-7)
    assert float(total) == pytest.approx(0.01 + 100 * 0.125 + 100 * 1e-4, rel=1e-4)
    far = dict(target, dbar=target["dbar"] + 3.0)  # Huber is linear past 1: 3 − 0.5
    assert student_loss(teacher, far, teacher, target)[1]["distance"] == pytest.approx(2.5, rel=1e-4)


def test_the_student_remembers_until_its_environment_is_done():
    obs = observations(3)
    torch.manual_seed(0)
    student = StudentModel(obs, GROUPS, "student", 6, distribution_cfg=GAUSSIAN).eval()
    with torch.no_grad():
        first = student(obs)
        assert first.shape == (3, 6) and student.get_hidden_state().shape == (2, 3, 128)
        assert student.graspability["dbar"].shape == (3,) and student.graspability["rotation6d"].shape == (3, 6)
        second = student(obs)  # the same view again: the memory makes it act otherwise
        assert not torch.allclose(first, second)
        student.reset(torch.tensor([1, 0, 0]))  # environment 0's episode ended
        third = student(obs)
    torch.testing.assert_close(third[0], first[0])
    assert not torch.allclose(third[1:], first[1:])



@pytest.fixture(scope="module")
def teacher(primitives_build, tmp_path_factory):
    """A one-iteration teacher on the one-object build (what it knows does not matter here), on
    pushes of its references, where a student must learn from it too."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("GOMP_DATA_CACHE", str(tmp_path_factory.mktemp("cache")))
        sets = shards.open(str(primitives_build(["cracker_box"], seed=5)))
        out = tmp_path_factory.mktemp("teacher") / "run"
        teacher_train(sets, out, TeacherConfig(envs=2, iterations=1, save_interval=1, mini_batches=1), **ENV,
                      starts="perturbed", perturbation=0.5)
        yield sets, out / "teacher.pt"


def test_a_short_distillation_trains_the_student_on_the_papers_loss_and_resumes(teacher, tmp_path):
    sets, teacher_path = teacher
    out = tmp_path / "student"
    config = StudentConfig(envs=2, iterations=2, save_interval=1)
    curve = train(sets, out, teacher_path, config, **ENV)
    assert [c["iteration"] for c in curve] == [0, 1]
    record = json.loads((out / "student.json").read_text())
    assert (record["starts"], record["perturbation"]) == ("perturbed", 0.5)  # the teacher's, not passed here
    assert record["env"]["arm_occlusion"] is True  # its cameras saw the arm, and its loop will
    before = {"env": {k: v for k, v in record["env"].items() if k != "arm_occlusion"}, "action_scale": record["action_scale"]}
    older = loop_env(before, sets, ["cracker_box"], 1, 0, ENV)
    assert older.cfg.arm_occlusion is False  # a student from before the arm's occlusion is evaluated as it trained
    older.close()
    assert all(c[k] > 0 for c in curve for k in ("action", "distance", "position", "rotation"))
    saved = torch.load(out / "model_1.pt", weights_only=False)
    labelled = read_policy(teacher_path)["actor_state_dict"]
    assert all(torch.equal(saved["teacher_state_dict"][k], labelled[k]) for k in labelled)  # the teacher only labels
    resumed = train(sets, out, teacher_path, StudentConfig(envs=2, iterations=3, save_interval=1, learning_rate=5e-4),
                    resume=True, **ENV)  # a resume continues the run's own settings
    assert [c["iteration"] for c in resumed] == [0, 1, 2]
    assert json.loads((out / "student.json").read_text())["config"] == asdict(replace(config, iterations=3))
    after = torch.load(out / "model_2.pt", weights_only=False)
    assert any(not torch.equal(saved["student_state_dict"][k], after["student_state_dict"][k]) for k in after["student_state_dict"])
    exported = torch.load(out / "student.pt", weights_only=False)
    assert exported["iteration"] == 2 and exported["obs_groups"]["student"] == ["proprio", "partial"]
    stopping = exported["stopping"]  # chosen on the loop's traces: no validation object here, so the training one's
    assert stopping["objects"] == ["cracker_box"] and stopping["starts"] == "perturbed" and len(stopping["grid"]) == 28
    best = max(g["total_success_rate"] for g in stopping["grid"])
    assert stopping["episodes"] == 8 and (stopping["epsilon"], stopping["window"]) in (
        [(e, k) for e in EPSILONS for k in WINDOWS] if stopping["chosen"] else [(EPSILON, WINDOW)])
    assert not stopping["chosen"] or next(g for g in stopping["grid"] if (g["epsilon"], g["window"]) == (
        stopping["epsilon"], stopping["window"]))["total_success_rate"] == best > 0
    assert (out / "curve.png").stat().st_size > 0 and json.loads((out / "student.json").read_text())["task"] == "student"


def test_the_cli_distils_and_says_what_is_missing(teacher, tmp_path):
    sets, teacher_path = teacher
    env = os.environ | {"GOMP_DATA_CACHE": str(tmp_path / "cache")}
    missing = subprocess.run([GOMP, "train", "--graspsets", sets.url, "--task", "student", "--out", str(tmp_path / "s")],
                             capture_output=True, text=True, env=env)
    assert missing.returncode == 2 and "needs --teacher" in " ".join((missing.stdout + missing.stderr).split())
    done = subprocess.run([GOMP, "train", "--graspsets", sets.url, "--task", "student", "--teacher", str(teacher_path),
                           "--out", str(tmp_path / "s"), "--envs", "2", "--iterations", "1", "--no-arm-occlusion"],
                          capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    assert "MSE(action)" in done.stdout and (tmp_path / "s" / "student.pt").is_file()
    report = tmp_path / "loop.json"
    loop = subprocess.run([GOMP, "eval", "--task", "student", "--checkpoint", str(tmp_path / "s" / "student.pt"),
                           "--episodes", "2", "--json", str(report), "--starts", "perturbed", "--perturbation", "0.5"],
                          capture_output=True, text=True, env=env)
    assert loop.returncode == 0, loop.stderr
    result = json.loads(report.read_text())
    assert (result["starts"], result["perturbation"]) == ("perturbed", 0.5)  # the task the student learnt, asked for
    assert result["arm_occlusion"] is False  # as it trained
    for key in ("success_rate", "grasp_success_after_stop", "total_success_rate", "direct_grasp_success_rate", "average_time_s"):
        assert key in result["overall"] and key in result["objects"]["cracker_box"]
    own = torch.load(tmp_path / "s" / "student.pt", weights_only=False)["stopping"]
    assert (result["epsilon"], result["window"]) == (own["epsilon"], own["window"])  # the student's own rule
    assert result["overall"]["episodes"] == 2 and f"stop when d̄ < {own['epsilon']} for {own['window']} steps" in loop.stdout
    told = subprocess.run([GOMP, "eval", "--task", "student", "--checkpoint", str(tmp_path / "s" / "student.pt"),
                           "--episodes", "1", "--json", str(report), "--epsilon", "0.35", "--window", "2"],
                          capture_output=True, text=True, env=env)
    assert told.returncode == 0 and (json.loads(report.read_text())["epsilon"], json.loads(report.read_text())["window"]) == (0.35, 2)
    table1 = subprocess.run([GOMP, "eval", "--task", "student", "--checkpoint", str(tmp_path / "s" / "student.pt"), "--no-stop",
                             "--episodes", "1", "--json", str(report), "--out", str(tmp_path / "strip")],
                            capture_output=True, text=True, env=env)
    assert table1.returncode == 0, table1.stderr
    as_teacher = json.loads(report.read_text())  # Table 1's columns: no stop, no grasp
    assert {"success_rate", "average_time_s", "final_dbar"} <= set(as_teacher["overall"]) and "epsilon" not in as_teacher
    assert "student at iteration" in table1.stdout and (tmp_path / "strip.png").stat().st_size > 0
    wrong = subprocess.run([GOMP, "eval", "--task", "student", "--checkpoint", str(teacher_path)], capture_output=True, text=True, env=env)
    assert wrong.returncode == 2 and "not a student file" in " ".join((wrong.stdout + wrong.stderr).split())
    no_sampler = subprocess.run([GOMP, "eval", "--task", "student", "--checkpoint", str(tmp_path / "s" / "student.pt"), "--refine",
                                 str(teacher_path)], capture_output=True, text=True, env=env)
    told = " ".join((no_sampler.stdout + no_sampler.stderr).split())
    assert no_sampler.returncode == 2 and "not a sampler checkpoint" in told and "Traceback" not in told, told


class ScriptedGraspability:
    """Stands in for the student's network in the loop: zero actions and a d̄ each environment
    reads off its own script, one value a step of its episode (the last repeated)."""

    def __init__(self, scripts: list[list[float]]) -> None:
        self.scripts, self.step = scripts, np.zeros(len(scripts), dtype=int)
        self.graspability: dict[str, torch.Tensor] = {}

    def __call__(self, obs):
        n = len(self.scripts)
        dbar = [script[min(k, len(script) - 1)] for script, k in zip(self.scripts, self.step)]
        self.step += 1
        self.graspability = {"dbar": torch.tensor(dbar), "position": torch.tensor([[0.5, 0.0, 0.1]]).repeat(n, 1),
                             "rotation6d": torch.tensor([[1.0, 0, 0, 0, -1, 0]]).repeat(n, 1)}
        return torch.zeros(n, 6)

    def reset(self, dones=None) -> None:
        self.step[slice(None) if dones is None else dones.numpy().astype(bool)] = 0


def test_the_stopping_rule_ends_an_episode_exactly_when_its_window_holds(teacher, monkeypatch, tmp_path):
    """K = 3, ε = 0.1: an environment whose d̄ falls below ε at its second step stops at its
    fourth, the first whose last three are all below; one that never falls runs to the
    time-out and counts as neither stopped nor grasped."""
    sets, _ = teacher
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path / "cache"))
    env = GompEnv(sets, 2, objects=["cracker_box"], partial_cloud=True, end_at_success=False, scales=(1.0,), **ENV)
    try:
        trials = {"cracker_box": TopDownRegrasp(env.objects[0].scene.obj, RegraspParams.from_build(sets.manifest["build"]))}
        scripts = [[0.5, 0.05, 0.2, 0.05, 0.05, 0.05], [0.5]]
        episodes = _run(env, ScriptedGraspability(scripts), trials, np.array([2, 1]), LoopConfig(epsilon=0.1, window=3), None)
    finally:
        env.close()
    stops = [e for e in episodes if e["env"] == 0]
    assert [e["stopped"] for e in stops] == [True, True] and [e["steps"] for e in stops] == [5, 5]  # below at 3, 4, 5
    assert stop_steps([Trace("cracker_box", np.array(scripts[0]), *[None] * 3)], 0.1, 3) == [5]  # the choice's replay agrees
    never = [e for e in episodes if e["env"] == 1]
    assert len(never) == 1 and not never[0]["stopped"] and not never[0]["grasp_success"] and never[0]["steps"] == 12


def test_a_stop_tries_the_grasp_the_sampler_refined(teacher, monkeypatch, tmp_path):
    """With `refine`, the grasp tried at a stop is the sampler's refinement of the prediction on
    the partial cloud: from the top, and moved off the scripted prediction (a point above the
    workspace centre, which holds nothing)."""
    sets, _ = teacher
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path / "cache"))
    env = GompEnv(sets, 1, objects=["cracker_box"], partial_cloud=True, end_at_success=False, scales=(1.0,), **ENV)
    try:
        params = RegraspParams.from_build(sets.manifest["build"])
        trials = {"cracker_box": TopDownRegrasp(env.objects[0].scene.obj, params)}
        refiner = GraspRefiner(RefineConfig(draws=8), params.clearance)
        episodes = _run(env, ScriptedGraspability([[0.05]]), trials, np.array([1]), LoopConfig(epsilon=0.1, window=3), None,
                        refiner)
    finally:
        env.close()
    assert len(episodes) == 1 and episodes[0]["stopped"]
    assert not episodes[0]["direct_grasp_success"]  # the scripted point holds nothing,
    assert isinstance(episodes[0]["direct_grasp_refined_success"], bool)  # and the baseline is refined as the stop's grasp is
    T = np.array(episodes[0]["T_world_grasp"])
    assert np.allclose(T[:3, 2], [0, 0, -1]) and np.linalg.norm(T[:3, 3] - [0.5, 0.0, 0.1]) > 0.005
