"""The batched partial-cloud observer (`gomp.envs.observer`): its shapes and empty views, and its
agreement with the ray cast of `gomp.envs.observations` on known objects."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from gomp.envs.observations import CAMERAS, WORKSPACE, visible_points
from gomp.envs.observer import SAMPLES, PartialClouds, surface_sample
from tests.test_observations import on_table, surface_distance


def observer(mesh: trimesh.Trimesh, envs: int, **config) -> PartialClouds:
    points, normals = surface_sample(mesh)
    clouds = PartialClouds(envs, **config)
    clouds.set_objects(points, normals, np.arange(envs))
    return clouds


def ray_cast_hits(mesh: trimesh.Trimesh, T: np.ndarray) -> np.ndarray:
    """Every noise-free ray hit of the three cameras inside the workspace."""
    hits = np.concatenate([visible_points(mesh, T, camera, np.random.default_rng(0), 0.0) for camera in CAMERAS])
    low, high = WORKSPACE
    return hits[np.all((hits >= low) & (hits <= high), axis=1)]


def test_clouds_are_batched_on_the_posed_surfaces_and_an_empty_view_is_zeros():
    mesh = trimesh.creation.box((0.16, 0.06, 0.21))
    turns = [Rotation.identity(), Rotation.from_euler("x", 90, degrees=True), Rotation.from_euler("zy", [30, 90], degrees=True)]
    poses = np.stack([on_table(mesh, r.as_matrix(), xy) for r, xy in zip(turns, [(0.5, 0.0), (0.45, 0.1), (0.6, -0.1)])])
    poses = np.concatenate([poses, poses[:1]])
    poses[3, 0, 3] = 2.0  # off the table, outside every camera's workspace crop
    clouds, seen = observer(mesh, 4, depth_noise=0.0)(poses)
    assert clouds.shape == (4, 512, 3) and clouds.dtype.is_floating_point and seen.shape == (4,)
    assert (seen[:3] > 512).all() and seen[3] == 0 and (clouds[3] == 0).all()
    for i in range(3):
        assert surface_distance(mesh, poses[i], clouds[i].double().numpy()).max() < 1e-4


@pytest.mark.parametrize("name", ["box", "mug"])
def test_the_seen_surface_agrees_with_the_ray_cast(name, ycb_mesh):
    """Each observed point lies within a pixel footprint of a ray-cast hit (nothing from the
    hidden side), and each hit has an observed sample near it (the visible side is covered)."""
    if name == "box":
        mesh = trimesh.creation.box((0.16, 0.06, 0.21))
    else:
        mesh = trimesh.load(ycb_mesh("025_mug"), force="mesh")
    poses = np.stack([on_table(mesh, Rotation.from_euler("xz", [a, b], degrees=True).as_matrix(), (0.5, 0.05))
                      for a, b in [(0, 0), (90, 40), (90, 200)]])
    every = observer(mesh, len(poses), depth_noise=0.0, count=SAMPLES * len(CAMERAS), candidates=SAMPLES)  # all seen, no draw
    clouds, seen = every(poses)
    for i, T in enumerate(poses):
        observed, hits = clouds[i, :seen[i]].double().numpy(), ray_cast_hits(mesh, T)
        precision = cKDTree(hits).query(observed)[0]
        coverage = cKDTree(observed).query(hits)[0]
        assert np.percentile(precision, 95) < 0.006, (name, i, np.percentile(precision, 95))
        assert np.percentile(coverage, 95) < 0.01, (name, i, np.percentile(coverage, 95))
