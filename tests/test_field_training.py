"""The field network trains on a small build's training split (its losses fall, the checkpoint
reloads) and is evaluated with MuJoCo grasp trials on the build's test object and on another build."""

from __future__ import annotations

import functools
import http.server
import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import torch

from scipy.spatial.transform import Rotation

from gomp.runners.field_eval import PoseResults, auroc, choose_epsilon, summary, write_report
from gomp.field.network import FieldNet
from gomp.modules.graspability import grasp_poses, graspability_loss, targets
from gomp.runners.field import TrainConfig, load, samples, train
from gomp_data import shards
from gomp_data.sim import RegraspParams, SimObject, TopDownRegrasp
from gomp_data.splits import draw_split

GOMP = str(Path(sys.executable).with_name("gomp"))


@pytest.fixture(scope="module")
def sets(primitives_build):
    return shards.open(str(primitives_build(["cracker_box", "small_cube", "soda_can"], seed=2)))


@pytest.fixture(scope="module")
def trained(sets, tmp_path_factory):
    out = tmp_path_factory.mktemp("field") / "field.pt"
    config = TrainConfig(states=24, epochs=40, batch_size=16, seed=0)
    return out, train(sets, out, config)


def test_split_is_by_object_seeded_and_stable_as_objects_are_added():
    ids = [f"o{i}" for i in range(400)]
    split = draw_split(ids, seed=4)
    assert split.side("all") == sorted(ids) and len(set(split.training) | set(split.validation) | set(split.test)) == 400
    assert 0.1 < len(split.validation) / 400 < 0.2 and 0.1 < len(split.test) / 400 < 0.2
    assert draw_split(ids[::-1], seed=4) == split and draw_split(ids, seed=5) != split
    more = draw_split(ids + [f"new{i}" for i in range(100)], seed=4, previous=draw_split(ids[:50], seed=4))
    assert all(set(draw_split(ids[:50], seed=4).side(s)) <= set(more.side(s)) for s in ("training", "validation", "test"))
    assert draw_split(ids[:300], seed=4).side("validation") == [i for i in split.validation if i in ids[:300]]
    for n in (1, 2, 3):  # a tiny split still trains on one, validates on one, tests on one, as far as it can
        for seed in range(20):
            small = draw_split([f"s{i}" for i in range(n)], seed)
            assert [len(small.side(s)) > 0 for s in ("training", "validation", "test")] == [True, n >= 2, n >= 3], small


def test_rotation_loss_is_the_same_for_a_grasp_and_its_half_turn():
    T = np.tile(np.eye(4), (8, 1, 1))
    T[:, :3, :3] = Rotation.random(8, random_state=2).as_matrix()
    turned = T.copy()
    turned[:, :3, :2] *= -1  # the same Panda grasp, turned by π about its approach axis
    prediction = {k: v + 0.01 for k, v in targets(np.zeros(8), T).items()}
    same, _ = graspability_loss(prediction, targets(np.zeros(8), T))
    half_turn, parts = graspability_loss(prediction, targets(np.zeros(8), turned))
    assert float(same) == pytest.approx(float(half_turn)) and parts["rotation"] == pytest.approx(1e-4, rel=1e-3)
    other = T.copy()
    other[:, :3, 0], other[:, :3, 1] = T[:, :3, 1], -T[:, :3, 0]  # a quarter turn is a different grasp
    assert graspability_loss(prediction, targets(np.zeros(8), other))[1]["rotation"] > 0.1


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
    T_world_obj = np.asarray(record["ref_T_world_obj"], dtype=np.float64)
    T_world_grasp = np.asarray(record["ref_T_world_grasp"], dtype=np.float64)
    regrasp = TopDownRegrasp(SimObject(sets.local_assets("cracker_box")), RegraspParams.from_build(sets.manifest["build"]))
    assert regrasp.params.clearance == 0.005
    trial, collider = regrasp.trial, regrasp.obj.collider
    T_obj_grasp, held = regrasp.run(T_world_obj, T_world_grasp)
    assert held.all()
    np.testing.assert_allclose(T_obj_grasp, record["ref_T_obj_grasp"], atol=1e-5)
    # The same grasps with object and hand sunk until the TCP is 2 mm above the table: the trial
    # (which has no table) still holds, the fingertips are below the table.
    sink = np.eye(4)[None].repeat(len(T_world_grasp), 0)
    sink[:, 2, 3] = 0.002 - T_world_grasp[:, 2, 3]
    assert trial.run(T_obj_grasp, sink @ T_world_obj).success.all()
    assert not regrasp.run(sink @ T_world_obj, sink @ T_world_grasp)[1].any()
    # The same grasps shifted half the stroke along the closing axis: a finger is in the object.
    shift = np.eye(4)
    shift[0, 3] = 0.04
    assert collider.in_collision(T_obj_grasp @ shift).all()
    assert not regrasp.run(T_world_obj, T_world_grasp @ shift)[1].any()


def test_training_lowers_both_losses_and_the_checkpoint_reloads(sets, trained):
    out, history = trained
    assert history["train"][-1] < 0.7 * history["train"][0]
    assert min(history["validation"]) < history["validation"][0]
    assert out.is_file() and out.with_suffix(".png").stat().st_size > 5000
    net, meta = load(out)
    split = sets.split()  # the build's split, as every trainer takes it
    assert meta["split"] == split.to_dict() and split.test
    assert meta["training_objects"] == split.training and meta["validation_objects"] == split.validation
    assert meta["graspsets"] == str(Path(sets.root).resolve())
    assert meta["shards"] == {s["path"]: s["sha256"] for s in sets.shards}
    clouds, target = samples(sets, meta["training_objects"], 24, seed=0)
    with torch.no_grad():
        trained, _ = graspability_loss(net(clouds), target)
        untrained, _ = graspability_loss(FieldNet().eval()(clouds), target)
    assert float(trained) < 0.7 * float(untrained)


def test_cli_refuses_an_unknown_task(tmp_path):
    exe = Path(sys.executable).with_name("gomp")
    result = subprocess.run([str(exe), "train", "--graspsets", str(tmp_path), "--task", "oracle", "--out",
                             str(tmp_path / "x.pt")], capture_output=True, text=True)
    assert result.returncode == 2 and "choose one of field, teacher, student" in result.stderr
    result = subprocess.run([str(exe), "eval", "--checkpoint", __file__, "--task", "oracle"], capture_output=True, text=True)
    assert result.returncode == 2 and "choose one of field, teacher, student" in result.stderr


def undefined_or(value: float):
    """What the report holds for a figure: null where it is undefined (NaN)."""
    return None if np.isnan(value) else pytest.approx(value)


def test_eval_labels_test_poses_with_trials_and_reports_consistently(sets, trained, tmp_path):
    checkpoint, _ = trained
    stem = tmp_path / "report"
    result = subprocess.run([GOMP, "eval", "--checkpoint", str(checkpoint), "--poses", "6", "--perturbed", "6",
                             "--out", str(stem)], capture_output=True, text=True)  # the build named in the checkpoint
    assert result.returncode == 0, result.stderr
    report = json.loads(stem.with_suffix(".json").read_text())
    poses = np.load(stem.with_suffix(".npz"))
    test_objects = sets.split().test  # by default the objects neither trained nor selected on
    assert report["split"] == "test" and report["objects"] == test_objects == sorted(set(poses["object_id"]))
    overall, g = report["overall"], poses["graspable"]
    assert overall["poses"] == len(g) > 0 and overall["graspable"] == int(g.sum())
    epsilon = report["epsilon"]  # null when no pose is graspable
    below = poses["predicted"] < (epsilon if epsilon is not None else -np.inf)
    assert overall["below_epsilon"] == int(below.sum())
    assert overall["success_rate_below_epsilon"] == undefined_or(g[below].mean() if below.any() else np.nan)
    assert overall["auroc_predicted"] == undefined_or(auroc(-poses["predicted"], g))
    assert sorted(np.unique(poses["kind"])) == [0, 1] and report["per_kind"]["perturbed references"]["poses"] == 6
    assert stem.with_suffix(".png").stat().st_size > 5000 and f"{overall['poses']} poses" in result.stdout
    assert "nan" not in result.stdout.lower()


def test_eval_on_another_builds_objects(trained, primitives_build, tmp_path):
    """`--graspsets OTHER --split all` evaluates on every object of another build; a side of its
    split with no object is a usage error naming it."""
    checkpoint, _ = trained
    other = primitives_build(["mug", "tissue_pack"], seed=4)
    run = lambda *a: subprocess.run([GOMP, "eval", "--checkpoint", str(checkpoint), "--graspsets", str(other), "--poses", "4",  # noqa: E731
                                     "--perturbed", "4", "--out", str(tmp_path / "other"), *a], capture_output=True, text=True)
    result = run("--split", "all")
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "other.json").read_text())
    other_sets = shards.open(str(other))
    assert report["objects"] == other_sets.object_ids and report["split"] == "all"
    empty = next(side for side in ("training", "validation", "test") if not other_sets.split().side(side))  # 2 objects, 3 sides
    refused = run("--split", empty)
    assert refused.returncode == 2 and f"no object with references in its {empty} split" in " ".join(refused.stderr.split())


def test_a_report_with_one_class_has_nulls_and_a_picture_without_warnings(tmp_path, recwarn):
    results = PoseResults(np.array(["a"] * 4), np.zeros(4, dtype=np.int8), np.linspace(0.1, 0.4, 4), np.linspace(0.1, 0.4, 4),
                          np.zeros(4, dtype=bool))
    report = {"epsilon": choose_epsilon(results.predicted, results.graspable), "overall": summary(results, 0.1)}
    write_report(report, results, tmp_path / "r")
    written = json.loads((tmp_path / "r.json").read_text())
    assert written["epsilon"] is None and written["overall"]["auroc_predicted"] is None and written["overall"]["poses"] == 4
    assert (tmp_path / "r.png").stat().st_size > 0 and not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


class Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


@pytest.fixture
def served(sets):
    """The build folder on a loopback HTTP server, as `python -m http.server` serves it (no range requests)."""
    handler = functools.partial(Quiet, directory=sets.root)
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/"
    server.shutdown()
    server.server_close()


def test_training_from_file_and_http_urls_gives_the_local_checkpoint(sets, served, tmp_path):
    env = os.environ | {"GOMP_DATA_CACHE": str(tmp_path / "cache")}
    weights = {}
    for name, url in (("local", sets.root), ("file", Path(sets.root).as_uri()), ("http", served)):
        out = tmp_path / f"{name}.pt"
        result = subprocess.run([GOMP, "train", "--graspsets", url, "--out", str(out), "--states", "6", "--epochs", "2"],
                                capture_output=True, text=True, env=env)
        assert result.returncode == 0, result.stderr
        data = torch.load(out, weights_only=True)
        assert data["graspsets"] == (str(Path(sets.root).resolve()) if name == "local" else url)
        weights[name] = (data["state_dict"], data["history"], data["training_objects"])
    for name in ("file", "http"):
        assert weights[name][1:] == weights["local"][1:], name
        for key, value in weights["local"][0].items():
            assert torch.equal(weights[name][0][key], value), (name, key)
    trained_on = set(weights["http"][2]) | set(torch.load(tmp_path / "http.pt", weights_only=True)["validation_objects"])
    assert len(list((tmp_path / "cache" / "remote-assets").iterdir())) == len(trained_on)  # fetched over HTTP, once each


def test_a_protocol_without_its_package_is_a_usage_error_naming_it(tmp_path):
    result = subprocess.run([GOMP, "train", "--graspsets", "s3://bucket/build", "--out", str(tmp_path / "x.pt")],
                            capture_output=True, text=True)
    assert result.returncode == 2 and "s3fs" in result.stderr and "gomp-data[s3]" in result.stderr and "Traceback" not in result.stderr


def test_validate_and_inspect_read_a_build_served_over_http(sets, served, tmp_path):
    exe = str(Path(sys.executable).with_name("gomp-data"))
    run = lambda *a: subprocess.run([exe, *a], capture_output=True, text=True)  # noqa: E731
    assert run("validate", served).returncode == 0
    shown = json.loads(run("inspect", served, "--json").stdout)
    assert shown["totals"] == sets.manifest["totals"]
    rendered = run("inspect", served, "--render", str(tmp_path / "pictures"))
    assert rendered.returncode == 0 and len(list((tmp_path / "pictures").glob("*.png"))) == len(sets.object_ids) + 1
    missing = run("inspect", served + "no-such-build/")
    assert missing.returncode == 2 and "manifest.json" in missing.stderr and "Traceback" not in missing.stderr
