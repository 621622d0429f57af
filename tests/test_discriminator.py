"""The grasp discriminator: its crops in the gripper frame, its ranking against chance on an
object it never saw (real samples moved off their poses, labelled by the MuJoCo trial), its
training's resume and record, and its use in the sampler's ranking and the CLI."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from gomp_data.errors import ConfigError
from gomp_data.grasps.se3dif.discriminator import (
    HALF_TURN, DiscriminatorConfig, DiscriminatorTraining, GraspDiscriminator, auc, crops, examples, fit,
    load_discriminator, scores,
)
from gomp_data.gripper import TCP_Z

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT = ROOT / "models" / "se3dif-compact.pt"
OBJECTS = ["cracker_box", "small_cube", "soda_can"]  # the field tests' build: no second build
QUICK = DiscriminatorTraining(steps=240, objects_per_step=8, grasps_per_object=16, validate_every=80)


def top_down(centre) -> np.ndarray:
    """A grasp approaching along −z with its TCP at `centre`."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = np.asarray(centre) - TCP_Z * T[:3, 2]
    return T


def box_cloud(size=0.04, points=2048) -> np.ndarray:
    from gomp_data.grasps.se3dif.data import surface_cloud

    return surface_cloud(trimesh.creation.box([size] * 3), np.random.default_rng(0), points)


def test_crops_see_the_object_in_the_hand_in_the_gripper_frame():
    cloud = box_cloud()
    held, away = top_down([0, 0, 0]), top_down([0.3, 0, 0])
    c, m = crops(cloud, np.stack([held, away]), 128, torch.Generator().manual_seed(0))
    assert c.shape == (2, 128, 6) and m.shape == (2, 128)
    assert m[0].all() and not m[1].any()  # a 4 cm cube fills the crop of a hand around it; none 30 cm away
    np.testing.assert_allclose(c[0, :, :3].abs().max(0).values.numpy(), [0.4, 0.4, 0.4], atol=0.02)  # ±2 cm × 20
    np.testing.assert_allclose(c[0, :, 3:].norm(dim=-1).numpy(), 1.0, atol=1e-5)
    # A half turn about the approach axis is the same grasp: the same points, x and y negated.
    turned = held @ np.diag([-1.0, -1.0, 1.0, 1.0])
    c2, m2 = crops(cloud, turned[None], 128, torch.Generator().manual_seed(0))
    torch.testing.assert_close(c2[0], c[0] * HALF_TURN, atol=1e-5, rtol=0)
    assert torch.equal(m2[0], m[0])


def test_auc_counts_how_often_a_success_outranks_a_failure():
    labels = np.array([1, 1, 0, 0], dtype=bool)
    assert auc(np.array([3.0, 2.0, 1.0, 0.0]), labels) == 1.0
    assert auc(np.array([0.0, 1.0, 2.0, 3.0]), labels) == 0.0
    assert auc(np.array([1.0, 0.0, 1.0, 0.0]), labels) == 0.5
    assert np.isnan(auc(np.array([1.0, 2.0]), np.array([True, True])))


def moved_off(grasps: np.ndarray, rng: np.random.Generator, copies: int = 4) -> np.ndarray:
    """Each grasp moved by N(0, 1.5 cm) and turned by N(0, 15°) about a random axis at its TCP."""
    T = np.repeat(grasps, copies, axis=0)
    turn = Rotation.from_rotvec(rng.normal(0.0, np.radians(15.0), (len(T), 3))).as_matrix()
    tcp = T[:, :3, 3] + TCP_Z * T[:, :3, 2] + rng.normal(0.0, 0.015, (len(T), 3))
    out = T.copy()
    out[:, :3, :3] = turn @ T[:, :3, :3]
    out[:, :3, 3] = tcp - TCP_Z * out[:, :3, 2]
    return out


@pytest.fixture(scope="module")
def labelled(primitives_build):
    """Per object: its cloud and the sampler's samples moved off their poses, labelled by the
    annotator (FCL, then the MuJoCo trial), the collision-free ones kept: about half succeed."""
    from gomp_data.grasps.artifacts import load_grasps
    from gomp_data.grasps.labels import check_grasps
    from gomp_data.grasps.se3dif.data import surface_cloud
    from gomp_data.sim import SimObject, TrialParams

    build = primitives_build(OBJECTS, seed=2)
    out = {}
    for i, object_id in enumerate(OBJECTS):
        obj = SimObject(build / "objects" / object_id / "assets")
        rng = np.random.default_rng(i)
        grasps = load_grasps(build / "objects" / object_id / "grasps")
        T = moved_off(grasps["T_obj_grasp"][~grasps["collision"]], rng)
        checked = check_grasps(obj.xml, obj.collider, T, TrialParams())
        free = ~checked["collision"]
        out[object_id] = (surface_cloud(obj.mesh, rng), T[free], checked["success"][free])
    return out


def test_the_discriminator_ranks_an_unseen_objects_grasps_far_better_than_chance(labelled, tmp_path):
    config = DiscriminatorConfig()
    sets = {i: examples(i, *labelled[i], config, seed=0) for i in OBJECTS}
    for i, (_, _, success) in labelled.items():
        assert 0.2 < success.mean() < 0.8, (i, success.mean())  # both labels well represented
    history = fit([sets["cracker_box"], sets["soda_can"]], [sets["small_cube"]], tmp_path / "d.pt", QUICK, config)
    net, saved = load_discriminator(tmp_path / "d.pt")
    cloud, grasps, success = labelled["small_cube"]
    logits = scores(net, cloud, grasps)
    assert auc(logits, success) == pytest.approx(max(history["validation_auc"]), abs=0.05)  # fresh crops, same grasps
    assert auc(logits, success) >= 0.75, auc(logits, success)  # chance: 0.5
    top = success[np.argsort(-logits)[: len(success) // 4]].mean()
    assert top >= success.mean() + 0.2, (top, success.mean())  # the top quarter succeeds far more often
    untrained = GraspDiscriminator(config)
    assert abs(auc(scores(untrained, cloud, grasps), success) - 0.5) < 0.2
    assert saved["training_objects"] == ["cracker_box", "soda_can"] and saved["validation_objects"] == ["small_cube"]


def test_training_resumes_from_its_checkpoint_and_refuses_other_data(labelled, tmp_path):
    config = DiscriminatorConfig(crop_points=32, widths=(16, 16), head=(16,))
    sets = [examples(i, *labelled[i], config, seed=0) for i in OBJECTS]
    short = replace(QUICK, steps=40, validate_every=20)
    out = tmp_path / "d.pt"
    fit(sets[:2], sets[2:], out, short, config)
    history = fit(sets[:2], sets[2:], out, replace(short, steps=80), config, resume=True)
    assert history["step"] == [20, 40, 60, 80]
    straight = fit(sets[:2], sets[2:], tmp_path / "straight.pt", replace(short, steps=80), config)
    assert straight["train"] == pytest.approx(history["train"])  # a resumed run is the uninterrupted one
    with pytest.raises(ConfigError, match="other data"):
        fit(sets[1:], sets[:1], out, replace(short, steps=100), config, resume=True)
    one_sided = examples("all_good", labelled["soda_can"][0], labelled["soda_can"][1], np.ones(len(labelled["soda_can"][1]), bool), config, 0)
    with pytest.raises(ConfigError, match="all_good"):
        fit([one_sided], sets[2:], tmp_path / "x.pt", short, config)


def test_the_sampler_keeps_the_grasps_the_discriminator_scores_highest(labelled, tmp_path):
    from gomp_data.grasps.se3dif.sample import sample_grasps
    from gomp_data.grasps.se3dif.train import load

    config = DiscriminatorConfig()
    sets = {i: examples(i, *labelled[i], config, seed=0) for i in OBJECTS}
    fit([sets["cracker_box"], sets["soda_can"]], [sets["small_cube"]], tmp_path / "d.pt", replace(QUICK, steps=80), config)
    net, _ = load_discriminator(tmp_path / "d.pt")
    sampler, _ = load(CHECKPOINT)
    cloud = labelled["small_cube"][0]
    by_energy = sample_grasps(sampler, cloud, 24, seed=3)
    by_score = sample_grasps(sampler, cloud, 24, seed=3, discriminator=net)
    assert by_score.shape == by_energy.shape == (24, 4, 4)
    assert scores(net, cloud, by_score).mean() > scores(net, cloud, by_energy).mean()  # same draw, other ranking


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(Path(sys.executable).with_name("gomp-data")), *args], capture_output=True, text=True)


def test_cli_says_what_a_build_without_failures_lacks_and_rejects_a_bad_checkpoint(primitives_build, tmp_path):
    build = primitives_build(OBJECTS, seed=2)  # its sampler samples nearly all succeed on these primitives
    run = cli("sampler", "train-discriminator", "--samples", str(build), "--out", str(tmp_path / "d.pt"), "--steps", "5")
    assert run.returncode == 2 and "successes and failures" in " ".join(run.stderr.split()), run.stdout + run.stderr
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    run = cli("sampler", "eval", "--checkpoint", str(CHECKPOINT), "--objects", "primitives", "--only", "soda_can",
              "--out", str(tmp_path / "b"), "--discriminator", str(tmp_path / "bad.pt"))
    assert run.returncode == 2 and "not a discriminator checkpoint" in " ".join(run.stderr.split()), run.stdout + run.stderr


def test_a_build_ranks_its_samples_by_a_discriminator_it_names(labelled, tmp_path):
    import json

    from gomp_data.files import sha256_file

    config = DiscriminatorConfig(crop_points=32, widths=(16, 16), head=(16,))
    sets = [examples(i, *labelled[i], config, seed=0) for i in OBJECTS]
    disc = tmp_path / "d.pt"
    fit(sets[:2], sets[2:], disc, replace(QUICK, steps=20, validate_every=20), config)
    out = tmp_path / "build"
    built = cli("build", "--objects", "primitives", "--only", "small_cube", "--stages", "grasps", "--out", str(out),
                "--grasp-candidates", "16", "--grasp-discriminator", str(disc), "--workers", "1")
    assert built.returncode == 0, built.stdout + built.stderr
    record = json.loads((out / "objects" / "small_cube" / "stage-grasps.json").read_text())
    assert record["params"]["se3dif"]["discriminator_sha256"] == sha256_file(disc)
    assert record["summary"]["candidates"] == 16
    # The stage's samples are the discriminator's choice: drawn again with the stage's seed, the
    # discriminator keeps the same set, the energy another.
    from gomp_data.grasps.se3dif.data import surface_cloud
    from gomp_data.grasps.se3dif.sample import sample_grasps
    from gomp_data.grasps.se3dif.train import load
    from gomp_data.sim import SimObject

    sampler, _ = load(CHECKPOINT)
    ranker, _ = load_discriminator(disc)
    obj = SimObject(out / "objects" / "small_cube" / "assets")
    cloud = surface_cloud(obj.mesh, np.random.default_rng(record["seed"]))
    as_built = {"collides": obj.collider.in_collision, "max_oversample": record["params"]["se3dif"]["max_oversample"]}
    stored = np.load(out / "objects" / "small_cube" / "grasps" / "T_obj_grasp.npy")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the stage's worker samples
    try:
        again = sample_grasps(sampler, cloud, 16, record["seed"], discriminator=ranker, **as_built)
        by_energy = sample_grasps(sampler, cloud, 16, record["seed"], **as_built)
    finally:
        torch.set_num_threads(threads)
    np.testing.assert_allclose(stored, again, atol=1e-5)
    assert not np.allclose(stored, by_energy, atol=1e-3)
    one_draw = tmp_path / "one-draw.pt"
    state = torch.load(CHECKPOINT, weights_only=True)
    state["model"]["oversample"] = 1
    torch.save(state, one_draw)
    for flags, message in (((str(CHECKPOINT),), "not a discriminator checkpoint"),
                           ((str(disc), "--grasp-sampler", "analytic"), "se3dif only"),
                           ((str(disc), "--grasp-checkpoint", str(one_draw)), "nothing for a discriminator to rank")):
        refused = cli("build", "--objects", "primitives", "--only", "small_cube", "--stages", "grasps",
                      "--out", str(tmp_path / "refused"), "--grasp-discriminator", *flags)
        assert refused.returncode == 2 and message in " ".join(refused.stderr.split()), refused.stdout + refused.stderr
        assert not (tmp_path / "refused" / "objects").exists()
