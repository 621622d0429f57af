"""Reference poses: the inversion algebra, and settling on generated objects."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from gomp_data.poses import to_qpos
from gomp_data.references.inversion import DEFAULT_HOME, invert_grasps
from gomp_data.references.select import deduplicate, farthest_point, keypoint_distance
from gomp_data.sim import Settler, SimObject, lowest_gripper_point, lowest_points, nearest_top_down, rest_on_table

EXE = str(Path(sys.executable).with_name("gomp-data"))


def random_grasps(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    T[:, :3, 3] = rng.normal(scale=0.1, size=(n, 3))
    return T


def test_inverted_grasp_is_top_down_at_home_and_object_rests_at_z0():
    mesh = trimesh.creation.box((0.06, 0.12, 0.05))
    G = random_grasps(200, 0)
    T = rest_on_table(invert_grasps(G), mesh.vertices)
    gripper = T @ G
    np.testing.assert_allclose(gripper[:, :3, 2], np.broadcast_to([0, 0, -1.0], (200, 3)), atol=1e-9)  # approach = −z
    np.testing.assert_allclose(gripper[:, :2, 3], np.broadcast_to(DEFAULT_HOME[:2], (200, 2)), atol=1e-9)
    lowest = (np.einsum("nij,kj->nki", T[:, :3, :3], mesh.vertices) + T[:, None, :3, 3])[..., 2].min(axis=1)
    np.testing.assert_allclose(lowest, 0.0, atol=1e-6)


def test_nearest_top_down_and_fingertip_height():
    tilted = np.eye(4)[None].repeat(1, 0)
    tilted[0, :3, :3] = Rotation.from_euler("xyz", [np.pi + 0.1, 0.05, 0.3]).as_matrix()
    tilted[0, :3, 3] = [0.5, 0.0, 0.2]
    top = nearest_top_down(tilted)[0]
    np.testing.assert_allclose(top[:3, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(top[:3, :3].T @ top[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(top[:3, :3]) == pytest.approx(1.0)
    assert lowest_gripper_point(top[None])[0] == pytest.approx(0.2 - 0.1122)


def test_keypoint_distance_selection_helpers():
    keypoints = trimesh.creation.box((0.1, 0.1, 0.1)).vertices
    T = np.tile(np.eye(4), (4, 1, 1))
    T[1, 0, 3] = 0.005  # a near duplicate of 0
    T[2, 0, 3] = 0.2
    T[3, 1, 3] = 0.1
    assert keypoint_distance(T[0], T[2], keypoints) == pytest.approx(0.2)
    assert deduplicate(T, np.arange(4), keypoints).tolist() == [0, 2, 3]
    assert farthest_point(T, 2, keypoints).tolist() == [0, 2]


def settle_assets(tmp_path: Path, mesh: trimesh.Trimesh, name: str) -> Path:
    path = tmp_path / f"{name}.stl"
    mesh.export(path)
    from gomp_data.assets.build import build_assets

    build_assets(path, tmp_path / name, object_id=name, mass=None, provenance={})
    return tmp_path / name


def test_box_settles_only_face_down(tmp_path):
    assets = settle_assets(tmp_path, trimesh.creation.box((0.06, 0.12, 0.05)), "box")
    mesh = trimesh.load(assets / "mesh.obj", force="mesh")
    R = Rotation.random(60, random_state=3).as_matrix()
    T = np.tile(np.eye(4), (60, 1, 1))
    T[:, :3, :3] = R
    T = rest_on_table(T, mesh.vertices)
    settled = Settler(assets / "object.xml").settle(T)
    # a box tilted at random falls over, unless it was already (almost) face down
    up = settled.T_world_obj[:, :3, :3].transpose(0, 2, 1)[:, :, 2]  # world z in the object frame
    face_down = np.abs(up).max(axis=1) > np.cos(np.deg2rad(2))
    assert face_down.all(), "every settled box rests on a face"
    started_face_down = np.abs(R.transpose(0, 2, 1)[:, :, 2]).max(axis=1) > np.cos(np.deg2rad(15))
    assert (settled.stable <= started_face_down).all()


@pytest.fixture(scope="module")
def reference_build(tmp_path_factory):
    out = tmp_path_factory.mktemp("references")
    folder = out / "meshes"
    folder.mkdir()
    trimesh.creation.box((0.06, 0.12, 0.05)).export(folder / "box.stl")
    trimesh.creation.icosphere(subdivisions=3, radius=0.03).export(folder / "ball.stl")
    trimesh.creation.cylinder(radius=0.02, height=0.2, sections=32).export(folder / "bottle.stl")
    result = subprocess.run([EXE, "build", "--objects", str(folder), "--out", str(out / "out"), "--stages", "references",
                             "--grasp-candidates", "300", "--workers", "2"], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    return out / "out"


def references_of(out: Path, object_id: str) -> dict:
    return json.loads((out / "objects" / object_id / "references" / "references.json").read_text())


def test_box_references_are_face_down_and_top_down(reference_build):
    refs = references_of(reference_build, "box")
    assert 1 <= len(refs["references"]) <= 10 and refs["home"] == list(DEFAULT_HOME)
    for r in refs["references"]:
        T = np.array(r["T_world_obj"])
        up = T[:3, :3].T[:, 2]
        assert np.abs(up).max() > np.cos(np.deg2rad(2))
        np.testing.assert_allclose(np.array(r["T_world_grasp"])[:3, 2], [0, 0, -1], atol=1e-6)
        assert r["trial_success"] and r["linvel"] < 0.01 and r["angvel"] < 0.1


def test_ball_references_rest_on_a_face_never_on_a_point(reference_build):
    """A ball's collision hull is a 64-vertex polytope: it rests on its facets. A reference that
    balanced it on a vertex or an edge would need the point rest the settling check removes."""
    refs = references_of(reference_build, "ball")
    assert refs["references"]
    assets = reference_build / "objects" / "ball" / "assets"
    meta = json.loads((assets / "meta.json").read_text())
    hull = np.concatenate([trimesh.load(assets / f, force="mesh").vertices for f in meta["hull_files"]])
    for r in refs["references"]:
        T = np.array(r["T_world_obj"])
        z = hull @ T[:3, :3].T[:, 2] + T[2, 3]
        touching = hull[z - z.min() < 1e-3]
        assert len(touching) >= 3 and np.linalg.matrix_rank(touching[1:] - touching[0], tol=1e-4) >= 2  # not a point or an edge
    cand = reference_build / "objects" / "ball" / "references" / "candidates"
    assert np.load(cand / "stable.npy").sum() < np.load(cand / "table_ok.npy").sum()


def test_kept_references_reproduce_at_rest_in_a_fresh_model(reference_build):
    """Re-simulate every kept reference from object.xml on a new plane: still at rest."""
    for object_id in ("box", "ball", "bottle"):
        refs = references_of(reference_build, object_id)["references"]
        xml = reference_build / "objects" / object_id / "assets" / "object.xml"
        spec = mujoco.MjSpec.from_file(str(xml))
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], friction=[0.5, 0.005, 0.0001])
        model = spec.compile()
        data = mujoco.MjData(model)
        for r in refs:
            T = np.array(r["T_world_obj"])[None]
            mujoco.mj_resetData(model, data)
            data.qpos[:7] = to_qpos(T)[0] + [0, 0, 0.003, 0, 0, 0, 0]
            for _ in range(1000):
                mujoco.mj_step(model, data)
            assert np.linalg.norm(data.qpos[:3] - T[0, :3, 3]) < 0.05
            assert np.linalg.norm(data.qvel[:3]) < 0.01 and np.linalg.norm(data.qvel[3:6]) < 0.1


def test_reference_grasps_leave_the_open_gripper_clear_of_the_object(reference_build):
    """Turning a grasp to approach straight down at the settled pose can put a finger into the
    object; such a reference is refused, as the annotator refuses a colliding candidate."""
    from gomp_data.gripper import GripperCollider

    for object_id in ("box", "ball", "bottle"):
        refs = references_of(reference_build, object_id)["references"]
        hulls = SimObject(reference_build / "objects" / object_id / "assets").hulls
        assert not GripperCollider(hulls).in_collision(np.array([r["T_obj_grasp"] for r in refs])).any()


def test_a_pose_whose_mesh_reaches_into_the_table_is_no_reference(tmp_path):
    """The hulls rest on the table, but where they do not cover the mesh (trimmed thin walls) the
    mesh can reach into it: such a pose is not one the object has. Here the cube's mesh is given
    bars that stick out 1 cm from every face, which no hull covers."""
    from gomp_data.grasps.annotate import AnnotationParams, annotate
    from gomp_data.references.build import NoReference, ReferenceParams, build_references

    assets = settle_assets(tmp_path, trimesh.creation.box((0.05, 0.05, 0.05)), "cube")
    annotate(assets, tmp_path / "grasps", AnnotationParams(candidates=60), seed=0)
    fine = build_references(assets, tmp_path / "grasps", tmp_path / "refs", ReferenceParams(num_references=3), seed=0)
    assert fine["settled"] > 0 and fine["kept"] > 0
    cube = trimesh.load(assets / "mesh.obj", force="mesh", process=False)
    fins = [trimesh.creation.box(extents) for extents in ((0.07, 0.005, 0.005), (0.005, 0.07, 0.005), (0.005, 0.005, 0.07))]
    trimesh.util.concatenate([cube, *fins]).export(assets / "mesh.obj")  # the hulls, object.xml and meta.json are the cube's
    with pytest.raises(NoReference, match=r"\d+ clear of the table, 0 settled"):
        build_references(assets, tmp_path / "grasps", tmp_path / "refs2", ReferenceParams(num_references=3), seed=0)
    assert (lowest_points(np.eye(4)[None], cube.vertices) == cube.vertices[:, 2].min()).all()
