"""The grasp annotator on generated boxes: collision model, antipodal candidates, MuJoCo trials."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from gomp_data.assets.build import build_assets
from gomp_data.grasps.antipodal import grasp_frames, sample_antipodal
from gomp_data.sim import GraspTrial
from gomp_data.gripper import CONTROL_POINTS, MAX_OPENING, TCP_Z, GripperCollider, collision_boxes, gripper_mesh


def box_assets(tmp_path, extents, mass, name="box"):
    path = tmp_path / f"{name}.stl"
    trimesh.creation.box(extents).export(path)
    out = tmp_path / name
    meta, _ = build_assets(path, out, object_id=name, mass=mass, provenance={})
    mesh = trimesh.load(out / "mesh.obj", force="mesh")
    hulls = [trimesh.load(out / f, force="mesh") for f in meta["hull_files"]]
    return out, mesh, hulls


def top_grasp(width_axis: int, depth: float = 0.0) -> np.ndarray:
    """A grasp from above (+z object axis down) closing along the given object axis."""
    closing = np.eye(3)[width_axis][None]
    approach = np.array([[0.0, 0.0, -1.0]])
    return grasp_frames(np.zeros((1, 3)), closing, approach, np.array([depth]))[0]


def test_gripper_geometry_follows_the_design_frame():
    palm, left, right = collision_boxes(MAX_OPENING)
    assert left.centre[0] - left.size[0] / 2 == pytest.approx(MAX_OPENING / 2)
    assert right.centre[0] + right.size[0] / 2 == pytest.approx(-MAX_OPENING / 2)
    assert palm.centre[2] - palm.size[2] / 2 == pytest.approx(-0.026)
    assert left.centre[2] + left.size[2] / 2 == pytest.approx(0.1122)
    lo, hi = gripper_mesh().bounds
    assert lo[2] < 0 < TCP_Z < hi[2]
    assert CONTROL_POINTS.shape == (5, 3)


def test_collision_batch_matches_single_queries_and_rejects_palm_inside(tmp_path):
    _, mesh, hulls = box_assets(tmp_path, (0.06, 0.12, 0.05), 0.3)
    collider = GripperCollider(hulls)
    grasp = top_grasp(0)
    far = grasp.copy()
    far[:3, 3] += [0, 0, 0.5]
    palm_inside = grasp.copy()
    palm_inside[:3, 3] = [0, 0, -0.01]  # the hand base inside the box
    poses = np.stack([grasp, far, palm_inside])
    hits = collider.in_collision(poses)
    assert hits.tolist() == [False, False, True]
    assert [collider.in_collision(p)[0] for p in poses] == hits.tolist()
    assert collider.in_collision(top_grasp(1))[0]  # the 0.12 side does not fit between the fingers


def test_antipodal_candidates_are_collision_free_and_fit_the_stroke(tmp_path):
    _, mesh, hulls = box_assets(tmp_path, (0.06, 0.12, 0.05), 0.3)
    collider = GripperCollider(hulls)
    c = sample_antipodal(mesh, collider, 300, np.random.default_rng(0))
    assert (~c.collision).sum() == 300
    np.testing.assert_array_equal(collider.in_collision(c.T_obj_grasp), c.collision)
    c = c.collision_free()
    assert (c.width < MAX_OPENING).all()
    R = c.T_obj_grasp[:, :3, :3]
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    # the chord centre sits between the finger pads
    tcp_local = np.einsum("nji,nj->ni", R, c.contacts.mean(axis=1) - c.T_obj_grasp[:, :3, 3])
    assert (tcp_local[:, 2] > 0.0585).all() and (tcp_local[:, 2] < 0.1122).all()


@pytest.fixture(scope="module")
def box_trials(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("box")
    out, mesh, hulls = box_assets(tmp, (0.06, 0.12, 0.05), 0.3)
    c = sample_antipodal(mesh, GripperCollider(hulls), 400, np.random.default_rng(1)).collision_free()
    return tmp, mesh, hulls, c, GraspTrial(out / "object.xml").run(c.T_obj_grasp)


def test_box_is_held_only_across_its_narrow_sides(box_trials):
    _, _, _, c, result = box_trials
    closing = np.abs(c.T_obj_grasp[:, :3, 0])
    across_long = closing[:, 1] > 0.9
    assert not across_long.any()  # a 0.12 m chord never fits the 0.08 m stroke
    assert result.success.mean() > 0.8
    held = c.T_obj_grasp[result.success][:, :3, 0]
    assert (np.abs(held[:, 1]) < 0.9).all()


def test_heavier_box_fails_more_trials(box_trials, tmp_path):
    _, _, _, c, light = box_trials
    out, _, _ = box_assets(tmp_path, (0.06, 0.12, 0.05), 3.0, name="heavy")
    heavy = GraspTrial(out / "object.xml").run(c.T_obj_grasp)
    assert heavy.success.mean() < light.success.mean() - 0.1


def test_an_object_wider_than_the_stroke_has_no_candidates_and_no_trials(tmp_path):
    out, mesh, hulls = box_assets(tmp_path, (0.1, 0.1, 0.1), 0.3, name="wide")
    c = sample_antipodal(mesh, GripperCollider(hulls), 50, np.random.default_rng(3), max_rounds=3)
    assert len(c.collision_free().width) == 0
    assert len(GraspTrial(out / "object.xml").run(c.collision_free().T_obj_grasp).success) == 0


def test_small_cube_succeeds_from_every_collision_free_candidate(tmp_path):
    out, mesh, hulls = box_assets(tmp_path, (0.02, 0.02, 0.02), 0.02, name="cube")
    c = sample_antipodal(mesh, GripperCollider(hulls), 100, np.random.default_rng(2)).collision_free()
    result = GraspTrial(out / "object.xml").run(c.T_obj_grasp)
    assert result.success.all(), np.flatnonzero(~result.success)
    assert (result.final_opening > 0.015).all()
    # a firmly held cube barely moves in the hand: ACRONYM's motion metrics stay small
    assert np.median(result.shaking_linear) < 0.01 and np.median(result.shaking_angular) < 0.1
