"""The default chain end to end, as a user runs it: `gomp-data build` with no sampler flag takes
its grasps from the shipped SE(3)-diffusion checkpoint through references and shards; the build
validates and reads; and a bad checkpoint stops the build before any object is built."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from gomp_data import shards
from gomp_data.files import sha256_file
from gomp_data.grasps.artifacts import ARRAYS, GraspSummary, load_grasps, load_summary
from gomp_data.grasps.se3dif.checkpoints import MAX_OVERSAMPLE, shipped_path
from gomp_data.shards.stream import GraspSetStream

EXE = str(Path(sys.executable).with_name("gomp-data"))
OBJECTS = ["small_cube", "soda_can"]


def cli(*args, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([EXE, *map(str, args)], capture_output=True, text=True, env=env)


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("chain") / "out"
    env = os.environ | {"GOMP_DATA_CACHE": str(out.parent / "cache")}
    result = cli("build", "--objects", "primitives", "--only", ",".join(OBJECTS), "--out", out, "--grasp-candidates", "60",
                 "--workers", "2", env=env)
    assert result.returncode == 0, result.stdout + result.stderr
    return out


def test_the_default_build_takes_its_grasps_from_the_shipped_sampler(built):
    manifest = json.loads((built / "manifest.json").read_text())
    grasps = manifest["build"]["params"]["grasps"]
    assert grasps["sampler"] == "se3dif" and "friction_cone" not in grasps
    assert grasps["se3dif"] == {"checkpoint": "se3dif-compact", "checkpoint_sha256": sha256_file(shipped_path("se3dif-compact")),
                                "max_oversample": MAX_OVERSAMPLE}
    for object_id in OBJECTS:
        entry = manifest["objects"][object_id]
        summary = load_summary(built / "objects" / object_id / "grasps")
        assert entry["status"] == "ok" and entry["grasp_sampler"] == "se3dif" and entry["references"] > 0
        assert summary.candidates == 60 and summary.checkpoint_sha256 == grasps["se3dif"]["checkpoint_sha256"]
        assert (entry["grasps"], entry["successes"]) == (summary.collision_free, summary.successes)
        assert entry["success_rate"] == summary.success_rate_collision_free > 0.5


def test_the_chains_shards_validate_and_hold_the_samplers_grasps(built):
    assert cli("validate", built).returncode == 0
    sets = shards.open(str(built))
    assert sorted(sets.object_ids) == OBJECTS and sorted(sets.split().side("all")) == OBJECTS
    for record in sets:
        labels = load_grasps(built / "objects" / record["object_id"] / "grasps")
        free = ~labels["collision"]
        assert record["grasp_sampler"] == "se3dif"
        np.testing.assert_array_equal(record["grasp_T_obj_grasp"], labels["T_obj_grasp"][free].astype(np.float32))
        np.testing.assert_array_equal(record["grasp_success"], labels["success"][free])
        assert record["ref_trial_success"].all() and len(record["ref_T_world_obj"]) <= 10
    batch = next(iter(torch.utils.data.DataLoader(GraspSetStream(str(built), batch_size="row_group"), batch_size=None)))
    assert sorted(batch["object_id"]) == OBJECTS
    shown = json.loads(cli("inspect", built, "--json").stdout)
    assert {o["object_id"]: o["grasp_sampler"] for o in shown["objects"]} == dict.fromkeys(OBJECTS, "se3dif")


def test_both_grasp_sources_write_one_artifact_set_and_summary(built, tmp_path):
    out = tmp_path / "analytic"
    result = cli("build", "--objects", "primitives", "--only", "small_cube", "--out", out, "--stages", "grasps",
                 "--grasp-sampler", "analytic", "--grasp-candidates", "30", "--workers", "1",
                 env=os.environ | {"GOMP_DATA_CACHE": str(built.parent / "cache")})
    assert result.returncode == 0, result.stderr
    folders = {"analytic": out / "objects" / "small_cube" / "grasps", "se3dif": built / "objects" / "small_cube" / "grasps"}
    files = {name: sorted(p.name for p in folder.iterdir()) for name, folder in folders.items()}
    assert files["analytic"] == files["se3dif"] == sorted([f"{a}.npy" for a in ARRAYS] + ["summary.json"])
    for name, folder in folders.items():
        summary = json.loads((folder / "summary.json").read_text())
        assert summary.keys() == GraspSummary.__dataclass_fields__.keys() and summary["sampler"] == name
        labels = load_grasps(folder)
        assert {len(v) for v in labels.values()} == {summary["candidates"]}
        assert summary["collision_free"] == int((~labels["collision"]).sum()) and not (labels["success"] & labels["collision"]).any()
    assert load_summary(folders["analytic"]).checkpoint_sha256 is None and load_summary(folders["se3dif"]).surface_points_drawn is None


def test_inspect_compares_the_two_grasp_sources_on_the_objects_built_with_both(built, tmp_path):
    other = tmp_path / "analytic"
    result = cli("build", "--objects", "primitives", "--only", "small_cube", "--out", other, "--grasp-sampler", "analytic",
                 "--grasp-candidates", "60", "--workers", "1", env=os.environ | {"GOMP_DATA_CACHE": str(built.parent / "cache")})
    assert result.returncode == 0, result.stderr
    shown = cli("inspect", built, "--against", other, "--json")
    assert shown.returncode == 0, shown.stderr
    report = json.loads(shown.stdout)
    (row,) = report["objects"]  # soda_can is built in one of them only
    assert row["object_id"] == "small_cube"
    for name, build in (("se3dif", built), ("analytic", other)):
        record = json.loads((build / "objects" / "small_cube" / "stage-grasps.json").read_text())
        assert row[name]["successes"] == record["summary"]["successes"] > 0
        assert row[name]["stage_seconds"] == record["seconds"] > 0
        assert row[name]["successes_per_second"] == pytest.approx(row[name]["successes"] / record["seconds"])
    for key in ("coverage_of_analytic_by_se3dif", "coverage_of_se3dif_by_analytic"):
        assert 0.0 < row[key] <= 1.0, key
    assert report["median"]["se3dif"]["successes"] == row["se3dif"]["successes"]
    same = cli("inspect", built, "--against", built, env=os.environ | {"COLUMNS": "1000"})
    assert same.returncode == 2 and "both builds' grasps come from one source" in same.stderr, same.stdout + same.stderr


@pytest.mark.parametrize("kind", ["missing", "truncated", "random bytes", "another torch file"])
def test_a_bad_checkpoint_is_a_usage_error_before_any_object_is_built(kind, tmp_path):
    checkpoint = tmp_path / "sampler.pt"
    if kind == "truncated":
        checkpoint.write_bytes(shipped_path("se3dif-compact").read_bytes()[:100_000])
    elif kind == "random bytes":
        checkpoint.write_bytes(np.random.default_rng(0).bytes(5000))
    elif kind == "another torch file":
        torch.save({"weights": torch.zeros(3)}, checkpoint)
    out = tmp_path / "out"
    result = cli("build", "--objects", "primitives", "--only", "small_cube", "--out", out, "--grasp-checkpoint", checkpoint,
                 env=os.environ | {"COLUMNS": "1000"})  # one line per message
    assert result.returncode == 2 and str(checkpoint) in result.stderr, result.stdout + result.stderr
    assert "Traceback" not in result.stderr and not (out / "objects").exists()


def test_a_checkpoint_changed_after_the_build_named_it_fails_the_object(built, tmp_path):
    from gomp_data.errors import ConfigError
    from gomp_data.grasps.se3dif.synthesize import SynthesisParams, synthesize

    params = SynthesisParams("se3dif-compact", "0" * 64, samples=4)
    with pytest.raises(ConfigError, match="no longer the checkpoint"):
        synthesize(built / "objects" / "small_cube" / "assets", tmp_path, params)
