"""The SE(3)-diffusion sampler: Lie helpers, the energy's score, training, sampling, the CLI and
the grasps stage, on real meshes and the committed compact checkpoint."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from gomp_data.grasps.se3dif.evaluate import coverage, emd
from gomp_data.grasps.se3dif.lie import perturb, random_rotations, so3_exp
from gomp_data.files import sha256_file
from gomp_data.grasps.se3dif.model import CONFIGS, SAMPLING_FIELDS, GraspDiffusionField, gripper_points, parameter_count

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT = ROOT / "models" / "se3dif-compact.pt"


def test_so3_exp_matches_scipy_and_perturb_composes_on_the_right():
    w = torch.tensor(np.random.default_rng(0).normal(0, 1.5, (64, 3)), dtype=torch.float64)
    w[0] = 0.0
    w[1] = 1e-6
    np.testing.assert_allclose(so3_exp(w).numpy(), Rotation.from_rotvec(w.numpy()).as_matrix(), atol=1e-12)
    R = random_rotations(64, torch.Generator().manual_seed(1), torch.float64)
    np.testing.assert_allclose((R.transpose(1, 2) @ R).numpy(), np.tile(np.eye(3), (64, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(torch.linalg.det(R).numpy(), 1.0, atol=1e-12)
    t = torch.zeros(64, 3, dtype=torch.float64)
    delta = torch.cat([torch.ones(64, 3, dtype=torch.float64), w], -1)
    Rp, tp = perturb(R, t, delta)
    np.testing.assert_allclose(Rp.numpy(), (R @ so3_exp(w)).numpy())
    np.testing.assert_allclose(tp.numpy(), 1.0)


def test_score_is_minus_the_energy_gradient_along_the_perturbation():
    net = GraspDiffusionField(CONFIGS["compact"]).double()
    g = torch.Generator().manual_seed(0)
    z = net.encode(torch.randn(1, 256, 6, generator=g, dtype=torch.float64))
    R = random_rotations(4, g, torch.float64)[None]
    t = torch.randn(1, 4, 3, generator=g, dtype=torch.float64)
    sigma = torch.full((1, 4), 0.3, dtype=torch.float64)
    score = net.score(R, t, sigma, z)
    h = 1e-6
    for k in range(6):
        step = torch.zeros(1, 4, 6, dtype=torch.float64)
        step[..., k] = h
        up, down = net.energy(*perturb(R, t, step), sigma, z), net.energy(*perturb(R, t, -step), sigma, z)
        np.testing.assert_allclose(score[..., k].detach().numpy(), (-(up - down) / (2 * h)).detach().numpy(), rtol=1e-5, atol=1e-7)


def test_configurations_and_gripper_points():
    assert gripper_points().shape == (30, 3)
    assert parameter_count(GraspDiffusionField(CONFIGS["paper"])) == pytest.approx(2.9e6, rel=0.05)
    assert CONFIGS["paper"].sampling_steps + 1 == 240
    assert parameter_count(GraspDiffusionField(CONFIGS["compact"])) < 0.2 * parameter_count(GraspDiffusionField(CONFIGS["paper"]))
    narrow, compact = CONFIGS["narrow"].to_dict(), CONFIGS["compact"].to_dict()
    assert {k for k in compact if narrow[k] != compact[k]} - set(SAMPLING_FIELDS) == {"name", "decoder"}  # the decoder's width alone
    assert (narrow["sampling_steps"], narrow["choice"], compact["choice"]) == (9, 2.5, 2.0)
    for bad in (0.0, -1.0, float("nan")):  # no round would be drawn
        with pytest.raises(ValueError, match="choice"):
            replace(CONFIGS["compact"], choice=bad)


def test_coverage_and_emd_see_a_collapsed_sampler():
    rng = np.random.default_rng(0)
    R = Rotation.random(200, random_state=1).as_matrix()
    reference = np.tile(np.eye(4), (200, 1, 1))
    reference[:, :3, :3] = R
    reference[:, :3, 3] = rng.uniform(-0.1, 0.1, (200, 3))
    collapsed = np.repeat(reference[:1], 200, axis=0)
    assert coverage(reference, reference) == 1.0 and emd(reference, reference, rng) == pytest.approx(0.0, abs=1e-9)
    assert coverage(collapsed, reference) < 0.05
    assert emd(collapsed, reference, rng) > 0.1
    half_turn = reference @ np.diag([-1.0, -1.0, 1.0, 1.0])  # the same grasps, fingers swapped
    assert coverage(half_turn, reference) == 1.0


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(Path(sys.executable).with_name("gomp-data")), *args], capture_output=True, text=True)


def test_training_lowers_the_held_out_loss_records_its_data_and_resumes(primitives_build, tmp_path):
    from dataclasses import replace

    from gomp_data.errors import ConfigError
    from gomp_data.splits import read_split
    from gomp_data.grasps.se3dif.train import TrainConfig, load, train

    build = primitives_build(["cracker_box", "small_cube", "soda_can", "tissue_pack"], seed=1, sampler="analytic")
    out = tmp_path / "sampler.pt"
    config = TrainConfig(steps=150, objects_per_step=4, grasps_per_object=16, validate_every=50)
    history = train(build, out, config)
    assert history["step"] == [50, 100, 150]
    assert history["validation"][-1] < history["validation"][0]
    net, meta = load(out)
    averaged, trained = meta["state_dict"], meta["trained_state_dict"]
    assert not torch.equal(averaged["energy_net.0.weight"], trained["energy_net.0.weight"])
    split = read_split(build)  # the build's split, as every trainer takes it
    assert meta["split"] == split.to_dict() and len(split.test) == 1
    assert meta["training_objects"] == split.training and meta["validation_objects"] == split.validation
    for object_id, hashes in meta["data"].items():
        assert hashes["success.npy"] == sha256_file(build / "objects" / object_id / "grasps" / "success.npy")
    assert out.with_suffix(".png").stat().st_size > 0
    resumed = train(build, out, replace(config, steps=200), resume=True)
    assert resumed["step"] == [50, 100, 150, 200] and resumed["validation"][:3] == history["validation"]
    with pytest.raises(ConfigError, match="another model configuration"):
        train(build, out, replace(config, steps=250), CONFIGS["paper"], resume=True)


def test_learning_rate_is_constant_then_falls_along_a_cosine_to_its_final_value():
    from gomp_data.grasps.se3dif.train import TrainConfig, learning_rate

    config = TrainConfig(steps=1000, learning_rate=1e-3, final_learning_rate=1e-5, decay_fraction=0.3)
    assert learning_rate(1, config) == learning_rate(700, config) == 1e-3
    assert learning_rate(850, config) == pytest.approx(0.5 * (1e-3 + 1e-5))
    assert learning_rate(1000, config) == pytest.approx(1e-5)
    assert learning_rate(999, config) > learning_rate(1000, config)


@pytest.fixture(scope="module")
def ycb_assets(mirror, tmp_path_factory):
    """Assets of a YCB object of the committed checkpoint's training split and of one it never
    saw, built from the mirror."""
    from gomp_data.datasets import open_source
    from gomp_data.pipelines.executors import LocalExecutor
    from gomp_data.pipelines.runner import BuildConfig, build, resolve_stages
    from gomp_data.pipelines.stages import default_params

    meta = torch.load(CHECKPOINT, weights_only=True)
    chosen = ["018_plum", "008_pudding_box"]
    assert chosen[0] in meta["training_objects"] and chosen[1] in meta["validation_objects"]
    out = tmp_path_factory.mktemp("ycb-assets")
    build(open_source("ycb", ycb_mirror=str(mirror)), BuildConfig(out=out, stages=resolve_stages(["assets"]),
          params=default_params(), seed=0), LocalExecutor(2), only=chosen)
    return out, chosen


def test_trained_checkpoint_samples_succeed_far_more_often_than_an_untrained_model(ycb_assets):
    from gomp_data.grasps.labels import check_grasps
    from gomp_data.grasps.se3dif.data import surface_cloud
    from gomp_data.grasps.se3dif.sample import sample_grasps
    from gomp_data.sim import SimObject, TrialParams
    from gomp_data.grasps.se3dif.train import load

    out, chosen = ycb_assets
    trained, meta = load(CHECKPOINT)
    torch.manual_seed(0)
    untrained = GraspDiffusionField(trained.config).eval()
    assert meta["history"]["validation"][-1] < meta["history"]["validation"][0]
    for object_id in chosen:  # one training object, one it never saw
        obj = SimObject(out / "objects" / object_id / "assets")
        cloud = surface_cloud(obj.mesh, np.random.default_rng(0))
        rates = {}
        for name, net in (("trained", trained), ("untrained", untrained)):
            grasps = sample_grasps(net, cloud, 48, seed=0)
            rates[name] = float(check_grasps(obj.xml, obj.collider, grasps, TrialParams())["success"].mean())
        assert rates["trained"] >= 0.5 and rates["untrained"] <= 0.1, (object_id, rates)


def test_more_rounds_are_drawn_only_where_few_draws_are_clear_and_the_clear_ones_come_first(ycb_assets):
    from gomp_data.grasps.se3dif.data import surface_cloud
    from gomp_data.grasps.se3dif.sample import encoded, energies, sample_grasps
    from gomp_data.grasps.se3dif.train import load
    from gomp_data.sim import SimObject

    out, chosen = ycb_assets
    net, _ = load(CHECKPOINT)
    k, n = net.config.oversample, 12
    cloud = surface_cloud(SimObject(out / "objects" / chosen[0] / "assets").mesh, np.random.default_rng(0))
    shape, centre = encoded(net, cloud, 0)
    rounds: list[tuple[np.ndarray, np.ndarray]] = []

    def collides_with_share(share: float):
        """A collision test that flags `share` of the draws, recording what it was shown."""
        def collides(T: np.ndarray) -> np.ndarray:
            flags = np.random.default_rng(len(rounds)).random(len(T)) < share
            rounds.append((T, flags))
            return flags
        return collides

    def run(share: float, **kwargs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rounds.clear()
        kept = sample_grasps(net, cloud, n, seed=0, collides=collides_with_share(share), **kwargs)
        return kept, np.concatenate([T for T, _ in rounds]), np.concatenate([f for _, f in rounds])

    def indices(kept: np.ndarray, drawn: np.ndarray) -> np.ndarray:
        return np.array([int(np.flatnonzero(np.all(np.isclose(drawn, g), axis=(1, 2)))[0]) for g in kept])

    kept, drawn, _ = run(0.0, max_oversample=4 * k)
    assert [len(T) for T, _ in rounds] == [k * n] and kept.shape == (n, 4, 4)  # all clear: one round
    kept, drawn, flags = run(0.6)
    assert len(rounds) == 1  # by default, k·n draws whatever their collisions
    assert "choice" not in torch.load(CHECKPOINT, weights_only=True)["model"] and net.config.choice == 2.0  # as it sampled
    kept, drawn, flags = run(0.6, max_oversample=4 * k)
    choice = net.config.choice
    clear = int(np.count_nonzero(~rounds[0][1]))
    assert clear < choice * n and len(rounds) >= 2
    assert len(rounds[1][0]) == max(n, math.ceil((choice * n - clear) * k * n / clear)) < k * n  # sized by the clear share
    assert np.count_nonzero(~flags) >= choice * n > np.count_nonzero(~flags[:-len(rounds[-1][0])])  # stops once enough
    assert not flags[indices(kept, drawn)].any()  # only clear draws kept
    clear_energy = energies(net, shape, centre, drawn[~flags])
    assert np.isin(indices(kept, drawn), np.flatnonzero(~flags)[np.argsort(clear_energy)[:n]]).all()  # the lowest energies
    np.testing.assert_array_equal(kept, run(0.6, max_oversample=4 * k)[0])  # seeded: the same draws
    kept, drawn, flags = run(1.0, max_oversample=3 * k)
    assert [len(T) for T, _ in rounds] == [k * n] * 3  # none clear: up to max_oversample·n draws
    assert np.isin(indices(kept, drawn), np.argsort(energies(net, shape, centre, drawn))[:n]).all()
    kept, drawn, flags = run(0.97, max_oversample=2 * k)
    assert 0 < np.count_nonzero(~flags) < n and np.isin(np.flatnonzero(~flags), indices(kept, drawn)).all()  # every clear one
    run(0.0, max_oversample=1)
    assert [len(T) for T, _ in rounds] == [n]  # at most means at most
    net.config = replace(net.config, choice=2.55)  # a configuration asking for more choice draws on: 31 clear for 12 kept
    _, _, flags = run(0.5, max_oversample=4 * k)
    assert np.count_nonzero(~flags) >= 31 > np.count_nonzero(~flags[:-len(rounds[-1][0])]) and len(rounds) >= 2


def test_the_cloud_collision_check_agrees_with_the_annotators_fcl_check(ycb_assets):
    from gomp_data.grasps.se3dif.data import surface_cloud
    from gomp_data.grasps.se3dif.evaluate import random_poses
    from gomp_data.grasps.se3dif.sample import hand_holds_points
    from gomp_data.sim import SimObject

    out, chosen = ycb_assets
    for object_id in chosen:
        obj = SimObject(out / "objects" / object_id / "assets")
        rng = np.random.default_rng(0)
        poses = random_poses(obj.mesh, 400, rng)
        collides = obj.collider.in_collision(poses)
        held = hand_holds_points(poses, surface_cloud(obj.mesh, rng)[:, :3])
        assert 0.2 < collides.mean() < 0.9, object_id  # both outcomes are well represented
        assert not (held & ~collides).any(), object_id  # a cloud point in the hand is a collision
        assert (held == collides).mean() >= 0.95, (object_id, (held == collides).mean())


def test_cli_samples_a_mesh_and_the_grasps_stage_labels_every_sample(ycb_mesh, tmp_path):
    mesh = ycb_mesh("011_banana")
    sampled = cli("sampler", "sample", "--checkpoint", str(CHECKPOINT), "--mesh", str(mesh), "-n", "20", "--out", str(tmp_path / "g.npy"))
    assert sampled.returncode == 0, sampled.stderr
    grasps = np.load(tmp_path / "g.npy")
    assert grasps.shape == (20, 4, 4)
    np.testing.assert_allclose(grasps[:, :3, :3].transpose(0, 2, 1) @ grasps[:, :3, :3], np.tile(np.eye(3), (20, 1, 1)), atol=1e-5)
    assert cli("sampler", "sample", "--checkpoint", str(tmp_path / "g.npy"), "--mesh", str(mesh)).returncode == 2

    out = tmp_path / "build"
    built = cli("build", "--objects", "primitives", "--only", "cracker_box", "--stages", "grasps", "--out", str(out),
                "--grasp-checkpoint", str(CHECKPOINT), "--grasp-candidates", "40", "--grasp-max-oversample", "8", "--workers", "1")
    assert built.returncode == 0, built.stdout + built.stderr
    folder = out / "objects" / "cracker_box" / "grasps"
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["sampler"] == "se3dif" and summary["candidates"] == 40 and summary["surface_points_drawn"] is None
    success, collision = np.load(folder / "success.npy"), np.load(folder / "collision.npy")
    assert len(success) == len(collision) == 40 and success.sum() == summary["successes"] > 0
    assert not (success & collision).any()  # colliding samples are never tried
    assert summary["success_rate"] == summary["successes"] / 40
    assert summary["collision_free"] == int((~collision).sum())
    record = json.loads((out / "objects" / "cracker_box" / "stage-grasps.json").read_text())
    assert record["params"]["se3dif"] == {"checkpoint": "se3dif-compact", "checkpoint_sha256": sha256_file(CHECKPOINT),
                                          "max_oversample": 8}
    analytic = cli("build", "--objects", "primitives", "--only", "cracker_box", "--stages", "grasps", "--out", str(out),
                   "--grasp-sampler", "analytic", "--grasp-max-oversample", "8")
    assert analytic.returncode == 2 and "--grasp-max-oversample" in analytic.stderr  # read by se3dif only


def test_cli_eval_writes_the_figures(tmp_path):
    report = tmp_path / "eval.json"
    run = cli("sampler", "eval", "--checkpoint", str(CHECKPOINT), "--objects", "primitives", "--only", "soda_can",
              "--out", str(tmp_path / "build"), "-n", "24", "--json", str(report), "--workers", "1")
    assert run.returncode == 0, run.stdout + run.stderr
    figures = json.loads(report.read_text())
    for key in ("success_rate", "collision_free_rate", "coverage", "emd", "grasps_per_second", "analytic_success_rate",
                "random_success_rate"):
        assert np.isfinite(figures[key]), key
    assert [o["object_id"] for o in figures["objects"]] == ["soda_can"] and figures["objects"][0]["samples"] == 24
    reseeded = tmp_path / "reseeded.json"
    run = cli("sampler", "eval", "--checkpoint", str(CHECKPOINT), "--objects", "primitives", "--only", "soda_can",
              "--out", str(tmp_path / "build"), "-n", "24", "--json", str(reseeded), "--workers", "1", "--sample-seed", "1")
    assert run.returncode == 0, run.stdout + run.stderr
    again = json.loads(reseeded.read_text())
    assert again["analytic_success_rate"] == figures["analytic_success_rate"]  # the same build's labels
    assert again["emd"] != figures["emd"]  # other draws
    assert (figures["sample_seed"], again["sample_seed"], again["seed"]) == (0, 1, 0)  # what made each is recorded
    assert again["sampling"]["choice"] == 2.0 and again["checkpoint_sha256"] == sha256_file(CHECKPOINT)
