"""The field network trains on a small build (its losses fall, the checkpoint reloads) and is
evaluated with MuJoCo grasp trials on its held-out object."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from scipy.spatial.transform import Rotation

from gomp.eval_field import auroc, choose_epsilon
from gomp.field_net import FieldNet, grasp_poses, loss, targets
from gomp.train_field import TrainConfig, load, samples, train
from gomp_data.training import split
from gomp_data import shards
from gomp_data.grasps.annotate import load_assets
from gomp_data.grasps.trial import GraspTrial
from gomp_data.gripper import GripperCollider
from gomp_data.references.build import top_down_trial

GOMP = str(Path(sys.executable).with_name("gomp"))


@pytest.fixture(scope="module")
def sets(primitives_build):
    return shards.open(str(primitives_build(["cracker_box", "small_cube", "soda_can"], seed=2)))


@pytest.fixture(scope="module")
def trained(sets, tmp_path_factory):
    out = tmp_path_factory.mktemp("field") / "field.pt"
    config = TrainConfig(states=24, epochs=12, batch_size=16, validation_fraction=0.34, seed=0)
    return out, train(sets, out, config)


def test_split_is_by_object_and_seeded():
    ids = [f"o{i}" for i in range(10)]
    training, validation = split(ids, 0.2, seed=4)
    assert len(validation) == 2 and not set(training) & set(validation) and sorted(training + validation) == ids
    assert split(ids, 0.2, seed=4) == (training, validation) and split(ids, 0.2, seed=5) != (training, validation)


def test_rotation_loss_is_the_same_for_a_grasp_and_its_half_turn():
    T = np.tile(np.eye(4), (8, 1, 1))
    T[:, :3, :3] = Rotation.random(8, random_state=2).as_matrix()
    turned = T.copy()
    turned[:, :3, :2] *= -1  # the same Panda grasp, turned by π about its approach axis
    prediction = {k: v + 0.01 for k, v in targets(np.zeros(8), T).items()}
    same, _ = loss(prediction, targets(np.zeros(8), T))
    half_turn, parts = loss(prediction, targets(np.zeros(8), turned))
    assert float(same) == pytest.approx(float(half_turn)) and parts["rotation"] == pytest.approx(1e-4, rel=1e-3)
    other = T.copy()
    other[:, :3, 0], other[:, :3, 1] = T[:, :3, 1], -T[:, :3, 0]  # a quarter turn is a different grasp
    assert loss(prediction, targets(np.zeros(8), other))[1]["rotation"] > 0.1


def test_grasp_poses_invert_the_6d_targets():
    T = np.tile(np.eye(4), (50, 1, 1))
    T[:, :3, :3] = Rotation.random(50, random_state=1).as_matrix()
    T[:, :3, 3] = np.random.default_rng(1).normal(size=(50, 3))
    target = targets(np.zeros(50), T)
    np.testing.assert_allclose(grasp_poses(target), T, atol=1e-6)


def test_auroc_is_the_pairwise_ordering_probability():
    rng = np.random.default_rng(3)
    scores, positive = rng.integers(0, 5, 300).astype(float), rng.random(300) < 0.3  # many ties
    pairs = scores[positive][:, None] - scores[~positive][None, :]
    assert auroc(scores, positive) == pytest.approx(((pairs > 0) + 0.5 * (pairs == 0)).mean())
    assert auroc(np.arange(6.0), np.arange(6) >= 3) == 1.0 and auroc(-np.arange(6.0), np.arange(6) >= 3) == 0.0
    assert np.isnan(auroc(scores, np.ones(300, dtype=bool)))


def test_epsilon_maximises_the_precision_weighted_f_score():
    dbar = np.array([0.05, 0.1, 0.12, 0.3, 0.5, 0.9])
    graspable = np.array([True, True, True, False, False, False])
    epsilon = choose_epsilon(dbar, graspable)
    assert 0.12 < epsilon < 0.3 and np.array_equal(dbar < epsilon, graspable)
    # below 0.11: precision 1, recall 2/3; below 0.4: precision 3/4, recall 1
    graspable = np.array([True, True, False, True, False, False])
    assert choose_epsilon(dbar, graspable, beta=0.5) == pytest.approx(0.11)  # precision first
    assert choose_epsilon(dbar, graspable, beta=4.0) == pytest.approx(0.4)  # recall first
    assert np.isnan(choose_epsilon(dbar, np.zeros(6, dtype=bool)))
    tied = np.array([0.1, 0.1, 0.2])
    assert choose_epsilon(tied, np.array([True, False, False])) == pytest.approx(0.15)


def test_top_down_trial_holds_at_references_and_refuses_fingers_in_the_table_or_object(sets):
    record = sets.record("cracker_box")
    xml = Path(sets.root) / record["object_xml"]
    T_world_obj = np.asarray(record["ref_T_world_obj"], dtype=np.float64)
    T_world_grasp = np.asarray(record["ref_T_world_grasp"], dtype=np.float64)
    trial, collider = GraspTrial(xml), GripperCollider(load_assets(xml.parent)[2])
    T_obj_grasp, held = top_down_trial(trial, collider, T_world_obj, T_world_grasp, clearance=0.005)
    assert held.all()
    np.testing.assert_allclose(T_obj_grasp, record["ref_T_obj_grasp"], atol=1e-5)
    # The same grasps with object and hand sunk until the TCP is 2 mm above the table: the trial
    # (which has no table) still holds, the fingertips are below the table.
    sink = np.eye(4)[None].repeat(len(T_world_grasp), 0)
    sink[:, 2, 3] = 0.002 - T_world_grasp[:, 2, 3]
    assert trial.run(T_obj_grasp, sink @ T_world_obj).success.all()
    assert not top_down_trial(trial, collider, sink @ T_world_obj, sink @ T_world_grasp, clearance=0.005)[1].any()
    # The same grasps shifted half the stroke along the closing axis: a finger is in the object.
    shift = np.eye(4)
    shift[0, 3] = 0.04
    assert collider.in_collision(T_obj_grasp @ shift).all()
    assert not top_down_trial(trial, collider, T_world_obj, T_world_grasp @ shift, clearance=0.005)[1].any()


def test_training_lowers_both_losses_and_the_checkpoint_reloads(sets, trained):
    out, history = trained
    assert history["train"][-1] < 0.7 * history["train"][0]
    assert min(history["validation"]) < history["validation"][0]
    assert out.is_file() and out.with_suffix(".png").stat().st_size > 5000
    net, meta = load(out)
    assert meta["validation_objects"] and not set(meta["validation_objects"]) & set(meta["training_objects"])
    assert meta["graspsets"] == str(Path(sets.root).resolve())
    assert meta["shards"] == {s["path"]: s["sha256"] for s in sets.shards}
    clouds, target = samples(sets, meta["training_objects"], 24, seed=0)
    with torch.no_grad():
        trained, _ = loss(net(clouds), target)
        untrained, _ = loss(FieldNet().eval()(clouds), target)
    assert float(trained) < 0.7 * float(untrained)


def test_cli_refuses_an_unknown_task(tmp_path):
    exe = Path(sys.executable).with_name("gomp")
    result = subprocess.run([str(exe), "train", "--graspsets", str(tmp_path), "--task", "teacher", "--out",
                             str(tmp_path / "x.pt")], capture_output=True, text=True)
    assert result.returncode == 2 and "only 'field'" in result.stderr


def test_eval_labels_held_out_poses_with_trials_and_reports_consistently(sets, trained, tmp_path):
    checkpoint, _ = trained
    stem = tmp_path / "report"
    result = subprocess.run([GOMP, "eval", "--checkpoint", str(checkpoint), "--poses", "6", "--perturbed", "6",
                             "--out", str(stem)], capture_output=True, text=True)  # the build named in the checkpoint
    assert result.returncode == 0, result.stderr
    report = json.loads(stem.with_suffix(".json").read_text())
    poses = np.load(stem.with_suffix(".npz"))
    _, meta = load(checkpoint)
    assert report["objects"] == meta["validation_objects"] and set(poses["object_id"]) == set(meta["validation_objects"])
    overall, g = report["overall"], poses["graspable"]
    assert overall["poses"] == len(g) > 0 and overall["graspable"] == int(g.sum())
    below = poses["predicted"] < report["epsilon"]
    assert overall["below_epsilon"] == int(below.sum())
    below_rate = g[below].mean() if below.any() else float("nan")
    assert overall["success_rate_below_epsilon"] == pytest.approx(below_rate, nan_ok=True)
    assert overall["auroc_predicted"] == pytest.approx(auroc(-poses["predicted"], g), nan_ok=True)
    assert sorted(np.unique(poses["kind"])) == [0, 1] and report["per_kind"]["perturbed references"]["poses"] == 6
    assert stem.with_suffix(".png").stat().st_size > 5000 and f"{overall['poses']} poses" in result.stdout


def test_eval_refuses_a_build_without_the_held_out_objects(sets, trained, primitives_build):
    checkpoint, _ = trained
    _, meta = load(checkpoint)
    other = primitives_build([o for o in sets.object_ids if o not in meta["validation_objects"]], seed=2)
    result = subprocess.run([GOMP, "eval", "--checkpoint", str(checkpoint), "--graspsets", str(other)],
                            capture_output=True, text=True)
    assert result.returncode == 2 and "lacks the checkpoint's held-out objects" in " ".join(result.stderr.split())
