"""The grasp refinement at a stop (`gomp.modules.grasp_refinement`): normals of a partial cloud,
and the shipped sampler taking a displaced grasp back to one that holds, on a real build."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from gomp.envs.observations import partial_cloud
from gomp.field.states import label, perturbed_references
from gomp.modules.grasp_refinement import GraspRefiner, RefineConfig, oriented_normals
from gomp_data import shards
from gomp_data.sim import RegraspParams, SimObject, TopDownRegrasp


def test_normals_of_a_seen_box_face_outwards():
    box = trimesh.creation.box((0.12, 0.06, 0.04))
    T = np.eye(4)
    T[:3, :3] = trimesh.transformations.rotation_matrix(0.5, [0, 0, 1])[:3, :3]
    T[:3, 3] = [0.5, 0.02, 0.02]
    cloud = partial_cloud(box, T, np.random.default_rng(0))
    normals = oriented_normals(cloud)
    local = (cloud - T[:3, 3]) @ T[:3, :3]  # object frame
    face = np.argmax(np.abs(local) / (np.array([0.06, 0.03, 0.02])), axis=1)  # the face each point is on
    truth = np.zeros_like(local)
    truth[np.arange(len(local)), face] = np.sign(local[np.arange(len(local)), face])
    agreement = np.einsum("ni,ni->n", normals @ T[:3, :3], truth)
    assert np.mean(agreement > 0.9) > 0.8  # within 25°: the rest are near edges, whose patches span two faces
    assert np.mean(agreement < 0) < 0.03  # hardly any inwards (turned towards the camera faced most squarely: 2 in 10)


@pytest.fixture(scope="module")
def tissue_pack(primitives_build):
    sets = shards.open(str(primitives_build(["mug", "tissue_pack"], seed=4)))
    return sets, sets.record("tissue_pack"), SimObject(sets.local_assets("tissue_pack"))


def test_refinement_brings_a_displaced_grasp_back_to_one_that_holds(tissue_pack):
    """3 cm sideways off the taught grasp the pack is held at 3 of 12 poses; the refinement, which
    starts from there and knows nothing of the taught grasp, holds it at all 12 (the primitives'
    mug, unlike any YCB object the sampler trained on, went from 2 to 4 in 10 in a trial run)."""
    sets, record, obj = tissue_pack
    rng = np.random.default_rng(0)
    poses = perturbed_references(np.asarray(record["ref_T_world_obj"], dtype=np.float64), 12, rng)
    taught = label(poses, record)[2]
    sideways = rng.normal(size=(len(poses), 3)) * [1, 1, 0]
    displaced = taught.copy()
    displaced[:, :3, 3] += 0.03 * sideways / np.linalg.norm(sideways, axis=1, keepdims=True)
    params = RegraspParams.from_build(sets.manifest["build"])
    refiner = GraspRefiner(RefineConfig(), params.clearance)
    refined = np.stack([refiner(partial_cloud(obj.mesh, T, rng), g) for T, g in zip(poses, displaced)])
    trial = TopDownRegrasp(obj, params)
    held = {name: trial.run(poses, grasps)[1].mean() for name, grasps in
            (("taught", taught), ("displaced", displaced), ("refined", refined))}
    assert held["taught"] > 0.8, held  # the build's own grasps hold: the test is about the refinement
    assert held["refined"] >= held["displaced"] + 0.4, held
    assert np.allclose(refined[:, :3, 2], [0, 0, -1])  # executed from the top
