"""Partial and full point clouds of objects on the table, ray cast with trimesh and embree."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from gomp.envs.observations import CAMERAS, Camera, full_cloud, partial_cloud


def on_table(mesh: trimesh.Trimesh, rotation: np.ndarray, xy=(0.5, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:2, 3] = xy
    T[2, 3] = -(mesh.vertices @ rotation.T)[:, 2].min()
    return T


def surface_distance(mesh: trimesh.Trimesh, T: np.ndarray, points: np.ndarray) -> np.ndarray:
    world = mesh.copy()
    world.apply_transform(T)
    return np.abs(trimesh.proximity.signed_distance(world, points))


def test_partial_cloud_lies_on_the_posed_surface_and_is_reproducible():
    mesh = trimesh.creation.cylinder(radius=0.03, height=0.12, sections=48)
    T = on_table(mesh, Rotation.from_euler("x", 90, degrees=True).as_matrix())  # lying on its side
    cloud = partial_cloud(mesh, T, np.random.default_rng(1), depth_noise=0.0)
    assert cloud.shape == (512, 3) and cloud.dtype == np.float32
    assert surface_distance(mesh, T, cloud).max() < 1e-5
    again = partial_cloud(mesh, T, np.random.default_rng(1), depth_noise=0.0)
    np.testing.assert_array_equal(cloud, again)
    noisy = partial_cloud(mesh, T, np.random.default_rng(1))
    distance = surface_distance(mesh, T, noisy)
    assert 0.0005 < distance.mean() < 0.004 and distance.max() < 0.012  # σ = 2 mm along the rays


def test_one_camera_sees_only_the_faces_turned_towards_it():
    mesh = trimesh.creation.box((0.1, 0.08, 0.06))
    T = on_table(mesh, np.eye(3))
    camera = Camera(position=(1.2, 0.0, 0.3))  # on the +x side, above the table
    cloud = partial_cloud(mesh, T, np.random.default_rng(0), cameras=(camera,), depth_noise=0.0)
    assert np.isclose(cloud[:, 0], 0.55, atol=1e-5).any() and np.isclose(cloud[:, 2], 0.06, atol=1e-5).any()
    assert not np.isclose(cloud[:, 0], 0.45, atol=1e-3).any()  # the far face is hidden
    assert not np.isclose(cloud[:, 2], 0.0, atol=1e-3).any()  # so is the bottom, on the table


def test_the_three_cameras_see_every_side_and_the_crop_drops_what_is_outside():
    mesh = trimesh.creation.box((0.1, 0.08, 0.06))
    cloud = partial_cloud(mesh, on_table(mesh, np.eye(3)), np.random.default_rng(0), depth_noise=0.0)
    for axis, value in ((0, 0.45), (0, 0.55), (1, -0.04), (1, 0.04), (2, 0.06)):
        assert np.isclose(cloud[:, axis], value, atol=1e-5).any()
    far = on_table(mesh, np.eye(3), xy=(1.5, 0.0))  # off the table's workspace
    with pytest.raises(ValueError, match="workspace"):
        partial_cloud(mesh, far, np.random.default_rng(0))
    assert len(CAMERAS) == 3


def test_full_cloud_is_the_sample_at_the_pose():
    rng = np.random.default_rng(2)
    sample = rng.normal(size=(512, 3)).astype(np.float32)
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=3).as_matrix()
    T[:3, 3] = [0.5, 0.1, 0.03]
    np.testing.assert_allclose(full_cloud(sample, T), sample @ T[:3, :3].T + T[:3, 3], atol=1e-6)
