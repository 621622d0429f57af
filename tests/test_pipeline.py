"""The runner and the build CLI on real objects: caching, failures, the lock, kill -9 and resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import trimesh

from gomp_data.datasets import open_source
from gomp_data.pipelines.executors import LocalExecutor
from gomp_data.pipelines.lock import BuildLock, BuildLocked
from gomp_data.pipelines.runner import BuildConfig, build, resolve_stages
from gomp_data.pipelines.stages import default_params



def cli(*args: str, env: dict | None = None, **kw) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("gomp-data")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, env=env, **kw)


@pytest.fixture()
def mesh_folder(tmp_path) -> Path:
    """Three good meshes in three formats, one garbage file and one empty file."""
    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.box((0.06, 0.12, 0.05)).export(folder / "box.stl")
    trimesh.creation.cylinder(radius=0.03, height=0.1, sections=48).export(folder / "can.ply")
    trimesh.creation.icosphere(subdivisions=2, radius=0.04).export(folder / "ball.obj")
    (folder / "garbage.off").write_bytes(os.urandom(2048))
    (folder / "empty.obj").write_bytes(b"")
    return folder


def run_build(folder: Path, out: Path, workers: int = 2, executor=None, retry_failed: bool = False, **params_update):
    params = default_params()
    params["assets"].update(params_update)
    config = BuildConfig(out=out, stages=resolve_stages(["assets"]), params=params, seed=7, retry_failed=retry_failed)
    return build(open_source(str(folder)), config, executor or LocalExecutor(workers))


class Sent(LocalExecutor):
    """The local pool, noting which objects reach it."""

    def __init__(self) -> None:
        super().__init__(1)
        self.ids: list[str] = []

    def map_unordered(self, fn, items, *args):
        def noted():
            for item in items:
                self.ids.append(item.object_id)
                yield item

        yield from super().map_unordered(fn, noted(), *args)


class NoWorkers:
    """The executor of a rerun that must settle every object from its records alone."""

    def map_unordered(self, fn, items, *args):
        for item in items:
            raise AssertionError(f"{item.object_id} was sent to a worker")
        yield from ()


def snapshot(out: Path) -> dict[str, bytes]:
    """Every artifact byte under OUT/objects, without the records' timings."""
    files = {}
    for p in sorted((out / "objects").rglob("*")):
        if p.is_file() and not p.name.startswith("stage-"):
            files[p.relative_to(out).as_posix()] = p.read_bytes()
    return files


def test_bad_objects_fail_alone_and_reruns_are_cached(mesh_folder, tmp_path):
    out = tmp_path / "out"
    first = {o.object_id: o for o in run_build(mesh_folder, out)}
    assert {i for i, o in first.items() if o.ok} == {"ball", "box", "can"}
    assert "empty" in first["empty"].stages[0].error["message"]
    assert first["garbage"].stages[0].error["type"] == "MeshError"
    record = json.loads((out / "objects" / "garbage" / "stage-assets.json").read_text())
    assert record["outcome"] == "failed" and record["error"]["message"]
    built = snapshot(out)

    second = run_build(mesh_folder, out, executor=NoWorkers())
    assert [s.status for o in second if o.ok for s in o.stages] == ["cached"] * 3
    assert {o.object_id for o in second if not o.ok} == {"empty", "garbage"}  # failures stand, not retried
    assert snapshot(out) == built

    retried = Sent()
    run_build(mesh_folder, out, executor=retried, retry_failed=True)
    assert sorted(retried.ids) == ["empty", "garbage"]  # only the failed objects are run again
    assert snapshot(out) == built

    changed = {o.object_id: o for o in run_build(mesh_folder, out, density=900.0)}
    assert all(changed[i].stages[0].status == "done" for i in ("ball", "box", "can"))
    meta = json.loads((out / "objects" / "box" / "assets" / "meta.json").read_text())
    assert meta["mass"] == pytest.approx(900.0 * 0.06 * 0.12 * 0.05, rel=1e-6)


def test_same_seed_same_bytes_whatever_the_workers(mesh_folder, tmp_path):
    run_build(mesh_folder, tmp_path / "a", workers=1)
    run_build(mesh_folder, tmp_path / "b", workers=2)
    assert snapshot(tmp_path / "a") == snapshot(tmp_path / "b")


def test_a_damaged_artifact_is_rebuilt(mesh_folder, tmp_path):
    out = tmp_path / "out"
    run_build(mesh_folder, out)
    hull = out / "objects" / "box" / "assets" / "hulls" / "hull_000.obj"
    hull.write_text("truncated")
    outcome = {o.object_id: o for o in run_build(mesh_folder, out)}["box"]
    assert outcome.stages[0].status == "done"
    assert hull.read_text() != "truncated"


def test_second_build_on_the_same_out_is_refused(tmp_path):
    with BuildLock(tmp_path):
        with pytest.raises(BuildLocked, match="another build is running"):
            BuildLock(tmp_path).__enter__()
    with BuildLock(tmp_path):  # released on exit, and a dead holder leaves nothing stuck
        pass


def test_cli_exit_codes_and_lock_message(mesh_folder, tmp_path):
    out = tmp_path / "out"
    assets = ("--stages", "assets")
    ok = cli("build", "--objects", str(mesh_folder), "--only", "box,ball", "--out", str(out), "--workers", "1", *assets)
    assert ok.returncode == 0, ok.stderr
    assert "2 of 2 objects built" in ok.stdout
    partial = cli("build", "--objects", str(mesh_folder), "--out", str(out), "--workers", "1", *assets)
    assert partial.returncode == 1
    assert "garbage" in partial.stdout and "MeshError" in partial.stdout
    assert cli("build", "--objects", str(tmp_path / "nowhere"), "--out", str(out)).returncode == 2
    assert cli("build", "--objects", str(mesh_folder), "--only", "nope", "--out", str(out)).returncode == 2
    assert cli("build", "--objects", str(mesh_folder), "--out", str(out), "--executor", "dask").returncode == 2
    assert cli("build", "--objects", str(mesh_folder), "--out", str(out), "--ray-address", "127.0.0.1:1").returncode == 2
    no_cluster = cli("build", "--objects", str(mesh_folder), "--out", str(out), "--executor", "ray", "--ray-address", "127.0.0.1:1")
    assert no_cluster.returncode == 2 and "no Ray cluster at 127.0.0.1:1" in no_cluster.stderr
    by_name = cli("build", "--objects", str(mesh_folder), "--out", str(out), "--executor", "ray", "--ray-address", "localhost:1")
    assert by_name.returncode == 2 and "no Ray cluster at localhost:1" in by_name.stderr
    with BuildLock(out):
        locked = cli("build", "--objects", str(mesh_folder), "--out", str(out), *assets)
    assert locked.returncode == 2 and "another build is running" in locked.stderr


def test_unreachable_mirror_fails_objects_not_the_build(tmp_path):
    env = os.environ | {"GOMP_DATA_CACHE": str(tmp_path / "cache")}
    result = cli(
        "build", "--objects", "ycb", "--only", "009_gelatin_box", "--ycb-mirror", "http://127.0.0.1:9/",
        "--out", str(tmp_path / "out"), env=env, timeout=120,
    )
    assert result.returncode == 1
    assert "009_gelatin_box" in result.stdout and "SourceError" in result.stdout


def test_kill_minus_nine_then_resume_equals_a_clean_build(mirror, tmp_path):
    """Kill the build (driver and workers) halfway, run it again: same files and shards as a
    clean build, and the result validates."""
    env = os.environ | {"GOMP_DATA_CACHE": str(tmp_path / "cache")}
    ids = "004_sugar_box,008_pudding_box,009_gelatin_box,011_banana,036_wood_block,040_large_marker"
    args = ["build", "--objects", "ycb", "--ycb-mirror", str(mirror), "--only", ids, "--workers", "2",
            "--grasp-candidates", "60", "--objects-per-shard", "4"]
    killed = tmp_path / "killed"
    exe = Path(sys.executable).with_name("gomp-data")
    proc = subprocess.Popen([str(exe), *args, "--out", str(killed)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(killed.glob("objects/*/stage-assets.json"))) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = len(list(killed.glob("objects/*/stage-assets.json")))
    assert 1 <= done_before < 6, "the kill should land halfway"
    assert cli(*args, "--out", str(killed), env=env).returncode == 0
    clean = tmp_path / "clean"
    assert cli(*args, "--out", str(clean), env=env).returncode == 0
    assert snapshot(killed) == snapshot(clean)
    assert not list(killed.glob("objects/*/.staging-*"))
    shards = sorted(p.name for p in (clean / "graspsets").iterdir())
    assert shards and shards == sorted(p.name for p in (killed / "graspsets").iterdir())
    for name in shards:
        assert (killed / "graspsets" / name).read_bytes() == (clean / "graspsets" / name).read_bytes()
    assert (killed / "manifest.json").read_bytes() == (clean / "manifest.json").read_bytes()
    assert cli("validate", str(killed)).returncode == 0
