"""The teacher's training run: the curricula, checkpoints and curve of a short PPO run, `--resume`
continuing from the newest checkpoint, and the CLI's usage errors. Whether it learns is a
benchmark (BENCHMARKS.md, issue 18), not a test."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, replace
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from gomp.envs.gomp_env import PAPER_TIMESTEP, EnvConfig
from gomp.runners.teacher import (ACTION_SCALES, REST_SPEEDS, TeacherConfig, episode_statistics, latest_checkpoint,
                                  read_policy, runner_config, stage, train)
from gomp.envs.initial import InitialParams
from gomp_data import shards
from gomp_data.errors import ConfigError

ENV = dict(episode_steps=12, initial=InitialParams(drops=32, grasps_tried=8))
GOMP = str(Path(sys.executable).with_name("gomp"))


@pytest.fixture(scope="module")
def sets(primitives_build, tmp_path_factory):
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("GOMP_DATA_CACHE", str(tmp_path_factory.mktemp("cache")))
        yield shards.open(str(primitives_build(["cracker_box"], seed=5)))


def test_the_curricula_ramp_from_the_papers_start_to_its_end():
    config = TeacherConfig(velocity_start=10, action_start=30, ramp=10)
    assert stage(0, config) == (REST_SPEEDS[0], ACTION_SCALES[0])
    speeds, scale = stage(15, config)
    assert speeds == pytest.approx(tuple((a + b) / 2 for a, b in zip(*REST_SPEEDS))) and scale == ACTION_SCALES[0]
    speeds, scale = stage(40, config)
    assert speeds == pytest.approx(REST_SPEEDS[1]) and scale == pytest.approx(ACTION_SCALES[1])
    assert stage(0, TeacherConfig(velocity_start=0, action_start=0, ramp=0)) == (REST_SPEEDS[1], ACTION_SCALES[1])
    assert stage(29, TeacherConfig(velocity_start=10, action_start=30, ramp=0)) == (REST_SPEEDS[1], ACTION_SCALES[0])
    with pytest.raises(ConfigError, match="schedule"):
        TeacherConfig(schedule="cosine")
    with pytest.raises(ConfigError, match="ramp"):
        TeacherConfig(ramp=-1)


def test_ppos_epochs_reach_rsl_rls_algorithm():
    assert runner_config(TeacherConfig())["algorithm"]["num_learning_epochs"] == 8  # the paper's
    assert runner_config(TeacherConfig(learning_epochs=2))["algorithm"]["num_learning_epochs"] == 2
    with pytest.raises(ConfigError, match="learning_epochs"):
        TeacherConfig(learning_epochs=0)


@pytest.fixture(scope="module")
def trained(sets, tmp_path_factory):
    out = tmp_path_factory.mktemp("teacher") / "run"
    curve = train(sets, out, TeacherConfig(envs=4, iterations=2, save_interval=1, mini_batches=2), **ENV)
    return out, curve


def test_episode_statistics_tell_the_tasks_success_from_all():
    def episode(start, success, turned):
        return {"start": start, "success": success, "return": 1.0 if success else -0.5, "off_table": False,
                "turned_deg": turned, "final_reach_m": 0.1}

    stats = episode_statistics([episode("perturbed", True, 10.0), episode("perturbed", True, 50.0),
                                episode("non-graspable", False, 90.0), episode("non-graspable", True, 44.0)])
    assert stats["success_rate"] == 0.75 and stats["task_success_rate"] == 0.5 and stats["task_episodes"] == 2
    assert stats["tipped"] == 0.5 and stats["mean_return"] == 0.625
    only_perturbed = episode_statistics([episode("perturbed", False, 0.0)])
    assert only_perturbed["task_success_rate"] is None and only_perturbed["success_rate"] == 0.0
    assert episode_statistics([])["success_rate"] is None


def test_a_short_run_checkpoints_and_resumes(sets, trained):
    out, curve = trained
    assert [c["iteration"] for c in curve] == [0, 1] and latest_checkpoint(out).name == "model_1.pt"
    assert json.loads((out / "teacher.json").read_text())["training_objects"] == ["cracker_box"]
    assert (out / "curve.png").stat().st_size > 0 and list(out.glob("events.out.tfevents.*"))
    saved = torch.load(out / "model_1.pt", weights_only=False)
    record = json.loads((out / "teacher.json").read_text())
    assert record["env"]["timestep"] == EnvConfig.timestep  # recorded though the caller left it to the default
    del record["env"]["timestep"]  # a record from before the step was recorded: it ran at the paper's
    (out / "teacher.json").write_text(json.dumps(record))
    assert read_policy(out / "model_1.pt")["env"]["timestep"] == PAPER_TIMESTEP
    resumed = train(sets, out, TeacherConfig(envs=2, iterations=3, save_interval=1, mini_batches=1, schedule="fixed",
                                             learning_epochs=1),
                    resume=True, starts="perturbed", approach="fixed",
                    **(ENV | {"episode_steps": 30}))  # a resume continues the run's own settings
    assert [c["iteration"] for c in resumed] == [0, 1, 2] and latest_checkpoint(out).name == "model_2.pt"
    meta = json.loads((out / "teacher.json").read_text())
    assert meta["config"] | {"iterations": 2} == asdict(TeacherConfig(envs=4, iterations=2, save_interval=1, mini_batches=2))
    assert meta["starts"] == "non-graspable" and meta["episode_steps"] == 12 and meta["config"]["iterations"] == 3
    assert meta["env"]["approach"] == "any"  # the run's own, though its record (from before the setting) lacked it
    assert meta["env"]["timestep"] == PAPER_TIMESTEP  # likewise its physics step
    after = torch.load(out / "model_2.pt", weights_only=False)
    assert saved["iter"] == 1 and after["iter"] == 2
    moved = [not torch.equal(saved["actor_state_dict"][k], after["actor_state_dict"][k]) for k in saved["actor_state_dict"]]
    assert any(moved)  # the third iteration trained the loaded networks on
    exported = torch.load(out / "teacher.pt", weights_only=False)
    assert exported["iteration"] == 2 and all(torch.equal(exported["actor_state_dict"][k], after["actor_state_dict"][k])
                                              for k in exported["actor_state_dict"])


def test_a_run_initialised_from_a_policy_starts_its_actor_there(sets, trained, tmp_path):
    """The actor starts from the policy's weights (a fresh actor of another seed is far from
    them), held through the critic's warm-up, then moved a little by PPO; its observation
    normalisation stays the policy's. The record says where it began; a policy whose actor reads
    other observations, a broken policy file and a folder holding another run are refused."""
    policy_path = trained[0] / "teacher.pt"
    policy = torch.load(policy_path, weights_only=False)["actor_state_dict"]
    config = TeacherConfig(envs=4, iterations=2, mini_batches=2, seed=1, save_interval=1, critic_warmup=1)

    def actor(out: Path, iteration: int) -> dict:
        return torch.load(out / f"model_{iteration}.pt", weights_only=False)["actor_state_dict"]

    def farthest(state: dict, prefix: str = "mlp") -> float:
        return max(float((state[k].float() - policy[k].float()).abs().max()) for k in policy if k.startswith(prefix))

    train(sets, tmp_path / "fresh", replace(config, iterations=1), **ENV)
    train(sets, tmp_path / "init", config, init=policy_path, **ENV)
    assert farthest(actor(tmp_path / "fresh", 0)) > 0.02
    assert all(torch.equal(actor(tmp_path / "init", 0)[k], policy[k]) for k in policy)  # the warm-up: only the critic learnt
    assert 0 < farthest(actor(tmp_path / "init", 1)) < 0.02 and farthest(actor(tmp_path / "init", 1), "obs_normalizer") == 0
    assert json.loads((tmp_path / "init" / "teacher.json").read_text())["initialised_from"] == str(policy_path.resolve())
    other = torch.load(policy_path, weights_only=False)
    other["obs_groups"] = other["obs_groups"] | {"actor": ["policy", "cloud", "goal"]}
    torch.save(other, tmp_path / "other.pt")
    with pytest.raises(ConfigError, match="is not this run's"):
        train(sets, tmp_path / "refused", config, init=tmp_path / "other.pt", **ENV)
    record = (trained[0] / "teacher.json").read_text()
    with pytest.raises(ConfigError, match="needs a folder of its own"):
        train(sets, trained[0], config, init=trained[0] / "model_1.pt", **ENV)
    assert (trained[0] / "teacher.json").read_text() == record  # its own run's record is left as it was
    del other["obs_groups"]
    torch.save(other, tmp_path / "broken.pt")
    with pytest.raises(ConfigError, match="without obs_groups"):
        train(sets, tmp_path / "broken", config, init=tmp_path / "broken.pt", **ENV)


@pytest.mark.parametrize("checkpoint", ["teacher.pt", "model_1.pt"])
def test_eval_runs_the_policy_and_reports_table_1s_columns(sets, trained, checkpoint, tmp_path):
    """The exported policy and rsl_rl's own checkpoint (read with teacher.json beside it)."""
    out, _ = trained
    env = os.environ | {"GOMP_DATA_CACHE": str(tmp_path / "cache")}
    report_path = tmp_path / "report.json"
    result = subprocess.run([GOMP, "eval", "--task", "teacher", "--checkpoint", str(out / checkpoint), "--episodes", "2",
                             "--json", str(report_path), "--out", str(tmp_path / "eval")], capture_output=True, text=True, env=env)
    assert result.returncode == 0, result.stderr
    report = json.loads(report_path.read_text())
    assert {"success_rate", "average_time_s", "final_dbar"} <= set(report["overall"]) and "cracker_box" in report["objects"]
    counted = report["overall"]["episodes"] + len(report["unstable_episodes"])
    assert counted == 2 and report["objects"]["cracker_box"]["seen"] and report["unseen"]["episodes"] == 0
    assert report["starts"] == "non-graspable"  # the paper's test, whatever the training started from
    assert (tmp_path / "eval.png").stat().st_size > 0 and "cracker_box" in result.stdout


def test_the_cli_refuses_what_it_cannot_train(sets, trained, tmp_path):
    env = os.environ | {"GOMP_DATA_CACHE": str(tmp_path / "cache")}
    for args, said in ((["--out", str(tmp_path / "t.pt")], "writes a folder"),
                       (["--out", str(tmp_path / "none"), "--resume"], "no checkpoint"),
                       (["--out", str(trained[0]), "--resume", "--init", str(trained[0] / "teacher.pt")], "--init starts a fresh run"),
                       (["--out", str(tmp_path / "x"), "--objects", "no_such_thing"], "no_such_thing")):
        result = subprocess.run([GOMP, "train", "--graspsets", sets.url, "--task", "teacher", *args],
                                capture_output=True, text=True, env=env)
        assert result.returncode == 2 and said in " ".join((result.stdout + result.stderr).split()), result.stderr


def test_a_goal_conditioned_run_gives_its_actor_the_target_and_evaluates_against_it(sets, tmp_path):
    """The baseline's run records its objective; its actor reads the `goal` group as well, in
    training and in the exported policy, and its evaluation scores each episode at its own target."""
    from gomp.runners.teacher import read_policy
    from gomp.runners.teacher_eval import EvalConfig, evaluate

    out = tmp_path / "goal"
    train(sets, out, TeacherConfig(envs=2, iterations=1, save_interval=1, mini_batches=1), objective="goal", **ENV)
    policy = read_policy(out / "teacher.pt")
    assert policy["env"]["objective"] == "goal" and policy["obs_groups"]["actor"] == ["policy", "cloud", "goal"]
    assert read_policy(out / "model_0.pt")["obs_groups"]["actor"] == ["policy", "cloud", "goal"]
    report, _ = evaluate(policy, sets, ["cracker_box"], EvalConfig(episodes=2, envs_per_object=2), goal_index=0)
    assert [e["goal"] for e in report["episodes"] + report["unstable_episodes"]] == [0, 0]
