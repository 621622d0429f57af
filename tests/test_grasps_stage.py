"""The grasps stage through the build CLI, and ACRONYM HDF5 export / import."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gomp_data.grasps.acronym import read_acronym, write_acronym
from gomp_data.grasps.artifacts import load_grasps
from gomp_data.gripper import GripperCollider
from gomp_data.sim import SimObject

EXE = str(Path(sys.executable).with_name("gomp-data"))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("grasps_build")
    result = subprocess.run([EXE, "build", "--objects", "primitives", "--only", "soda_can,small_cube", "--out", str(out),
                             "--stages", "grasps", "--grasp-sampler", "analytic", "--grasp-candidates", "60", "--workers", "2"],
                            capture_output=True, text=True, env={"GOMP_DATA_CACHE": str(out / "cache"), "PATH": ""})
    assert result.returncode == 0, result.stdout + result.stderr
    return out


def test_stage_labels_every_candidate(built):
    for object_id in ("soda_can", "small_cube"):
        folder = built / "objects" / object_id / "grasps"
        grasps = load_grasps(folder)
        summary = json.loads((folder / "summary.json").read_text())
        assert (~grasps["collision"]).sum() == 60 == summary["collision_free"]
        assert not (grasps["success"] & grasps["collision"]).any()  # colliding candidates are never tried
        assert summary["success_rate_collision_free"] > 0.5
        hulls = SimObject(built / "objects" / object_id / "assets").hulls
        assert not GripperCollider(hulls).in_collision(grasps["T_obj_grasp"][grasps["success"]]).any()
        np.testing.assert_array_equal(grasps["score"] > 0, grasps["success"])


def test_export_has_acronym_keys_shapes_and_dtypes(built, tmp_path):
    dest = tmp_path / "h5"
    result = subprocess.run([EXE, "grasps", "export", str(built), "--format", "acronym", "--dest", str(dest)],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    with h5py.File(dest / "soda_can.h5", "r") as f:
        n = f["grasps/transforms"].shape[0]
        assert n == 60 and f["grasps/transforms"].shape == (n, 4, 4) and f["grasps/transforms"].dtype == np.float64
        assert f["grasps/qualities/flex/object_in_gripper"].dtype == np.int64
        for phase in ("closing", "shaking"):
            for kind in ("linear", "angular"):
                assert f[f"grasps/qualities/flex/object_motion_during_{phase}_{kind}"].shape == (n,)
        assert f["gripper/type"][()].decode() == "panda"
        assert f["gripper/configuration"][()].tolist() == [0.04]
        assert f["object/scale"][()] == 1.0
        assert f["object/com"].shape == (3,) and f["object/inertia"].shape == (3, 3)
        assert Path(f["object/file"][()].decode()).name == "mesh.obj"
    meta = json.loads((built / "objects" / "soda_can" / "assets" / "meta.json").read_text())
    np.testing.assert_allclose(read_acronym(dest / "soda_can.h5").inertia, meta["inertia"])


def _datasets(path: Path) -> dict:
    with h5py.File(path, "r") as f:
        out = {}
        f.visititems(lambda k, v: out.__setitem__(k, v[()]) if isinstance(v, h5py.Dataset) else None)
        return out


def test_acronym_file_round_trips(tmp_path):
    """A file laid out as ACRONYM's (written with plain h5py, flipped inertia signs) survives import → export."""
    rng = np.random.default_rng(0)
    original = tmp_path / "Mug_1a_0.01.h5"
    with h5py.File(original, "w") as f:
        transforms = np.tile(np.eye(4), (5, 1, 1))
        transforms[:, :3, :3] = Rotation.random(5, random_state=1).as_matrix()
        transforms[:, :3, 3] = rng.normal(scale=0.1, size=(5, 3))
        f["grasps/transforms"] = transforms
        f["grasps/qualities/flex/object_in_gripper"] = np.array([1, 0, 1, 1, 0], dtype=np.int64)
        for phase in ("closing", "shaking"):
            for kind in ("linear", "angular"):
                f[f"grasps/qualities/flex/object_motion_during_{phase}_{kind}"] = rng.uniform(size=5)
        f["gripper/type"] = "panda"
        f["gripper/configuration"] = np.array([0.04])
        f["object/file"] = "meshes/Mug/1a.obj"
        for key, value in {"scale": 0.01, "mass": 0.3, "density": 150.0, "friction": 1.0, "volume": 0.002}.items():
            f[f"object/{key}"] = value
        f["object/com"] = np.array([0.001, 0.002, 0.03])
        f["object/inertia"] = np.array([[1e-3, -2e-5, 3e-5], [-2e-5, 2e-3, -4e-5], [3e-5, -4e-5, 3e-3]])
    grasps = read_acronym(original)
    assert grasps.inertia[0, 1] == pytest.approx(2e-5)  # stored signs are flipped
    copy = tmp_path / "copy.h5"
    write_acronym(copy, grasps)
    a, b = _datasets(original), _datasets(copy)
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        assert np.asarray(a[key]).dtype.kind == np.asarray(b[key]).dtype.kind, key
