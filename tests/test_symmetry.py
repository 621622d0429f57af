"""An object's rotational symmetries from its surface, and references closed under them."""

from __future__ import annotations

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from gomp.field import is_success
import gomp.field.symmetry as symmetry
from gomp.field.symmetry import CONTINUOUS_STEP, cached_symmetries, symmetric_references, symmetries

ROUND = round(360 / CONTINUOUS_STEP)


def mug() -> trimesh.Trimesh:
    """A cylinder with a handle: round but for the handle, so no turn is a symmetry."""
    body = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=64)
    handle = trimesh.creation.box((0.03, 0.015, 0.05))
    handle.apply_translation((0.055, 0, 0.02))  # off the middle, or a half turn about it would hold
    return trimesh.util.concatenate([body, handle])


def cup() -> trimesh.Trimesh:
    """A truncated cone, off the origin and tilted: round about its own axis, no flip."""
    mesh = trimesh.creation.revolve([[0, 0], [0.03, 0], [0.045, 0.08], [0, 0.08]], sections=64)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(0.7, (1, 1, 0)))
    mesh.apply_translation((0.03, -0.02, 0.05))
    return mesh


def test_the_group_of_each_shape():
    assert len(symmetries(trimesh.creation.box((0.16, 0.06, 0.21)))) == 4  # three half turns: D2
    assert len(symmetries(trimesh.creation.cylinder(radius=0.03, height=0.1, sections=64))) == 2 * ROUND  # round and a flip
    assert len(symmetries(cup())) == ROUND
    assert len(symmetries(mug())) == 1


def test_the_symmetries_are_searched_once_per_mesh_file(tmp_path, monkeypatch):
    """The cache gives the search's own result, reads it back without searching again, and a
    different mesh file is searched anew."""
    files = {}
    for name, mesh in (("cup", cup()), ("mug", mug())):
        files[name] = tmp_path / f"{name}.obj"
        mesh.export(files[name])
    first = cached_symmetries(trimesh.load(files["cup"], force="mesh"), files["cup"], tmp_path / "cache")
    assert len(first) == ROUND
    searched = []
    monkeypatch.setattr(symmetry, "symmetries", lambda mesh: searched.append(mesh) or np.eye(4)[None])
    np.testing.assert_array_equal(cached_symmetries(trimesh.load(files["cup"], force="mesh"), files["cup"], tmp_path / "cache"), first)
    assert not searched
    cached_symmetries(trimesh.load(files["mug"], force="mesh"), files["mug"], tmp_path / "cache")
    assert len(searched) == 1


def test_each_symmetry_maps_the_surface_onto_itself():
    mesh = cup()
    points = trimesh.sample.sample_surface(mesh, 4000, seed=0)[0]
    surface = cKDTree(trimesh.sample.sample_surface(mesh, 20000, seed=1)[0])
    for M in symmetries(mesh):
        moved = points @ M[:3, :3].T + M[:3, 3]
        assert surface.query(moved)[0].mean() < 2e-3  # metres: the sample's own spacing
    axis = Rotation.from_matrix(symmetries(mesh)[1][:3, :3]).as_rotvec()
    expected = trimesh.transformations.rotation_matrix(0.7, (1, 1, 0))[:3, 2]
    assert abs(abs(axis @ expected) / np.linalg.norm(axis) - 1) < 1e-3


def test_symmetric_references_are_the_same_state_and_grasp():
    mesh = cup()
    group = symmetries(mesh)
    rng = np.random.default_rng(0)
    refs = np.tile(np.eye(4), (3, 1, 1))
    refs[:, :3, :3] = Rotation.random(3, random_state=1).as_matrix()
    refs[:, :3, 3] = rng.uniform(-0.1, 0.1, (3, 3))
    grasps = np.tile(np.eye(4), (3, 1, 1))
    grasps[:, :3, :3] = Rotation.random(3, random_state=2).as_matrix()
    grasps[:, :3, 3] = rng.uniform(-0.05, 0.05, (3, 3))
    moved, held = symmetric_references(refs, grasps, group)
    assert moved.shape == (3 * len(group), 4, 4) and held.shape == moved.shape
    world = (moved @ held).reshape(3, len(group), 4, 4)
    np.testing.assert_allclose(world, np.broadcast_to((refs @ grasps)[:, None], world.shape), atol=1e-9)
    np.testing.assert_allclose(moved[:: len(group)], refs)  # the identity first: the built references kept in order


def test_a_cup_turned_about_its_axis_succeeds_only_with_its_symmetries():
    mesh = cup()
    group = symmetries(mesh)
    ref = np.eye(4)
    turned = ref @ group[len(group) // 3]  # 120° about the cup's own axis
    still = torch.zeros(1)
    strict = torch.from_numpy(ref[None, None])
    closed = torch.from_numpy(symmetric_references(ref[None], np.eye(4)[None], group)[0][None])
    pose = torch.from_numpy(turned[None])
    assert not is_success(pose, strict, still, still)
    assert is_success(pose, closed, still, still)
