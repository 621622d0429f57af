"""Training states for the field network: random resting poses, perturbed references, labels."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from gomp.field import states
from gomp_data import shards
from gomp_data.sim import SimObject


@pytest.fixture(scope="module")
def record(primitives_build):
    out = primitives_build(["cracker_box"], seed=5)
    return shards.open(str(out)).record("cracker_box"), out


def lowest_point(mesh: trimesh.Trimesh, T: np.ndarray) -> np.ndarray:
    return np.einsum("nij,vj->nvi", T[:, :3, :3], mesh.vertices)[..., 2].min(1) + T[:, 2, 3]


def test_a_reference_is_graspable_and_keeps_its_own_grasp(record):
    r, _ = record
    refs = r["ref_T_world_obj"].astype(np.float64)
    dbar, nearest, grasps = states.label(refs, r)
    assert np.array_equal(nearest, np.arange(len(refs)))
    assert np.all(dbar <= 1e-6)  # D to itself is 0 (1e-9 after the gradient clamp), and d_soft ≤ the minimum
    np.testing.assert_allclose(grasps, r["ref_T_world_grasp"], atol=1e-5)


def test_states_cover_both_sides_of_the_threshold_and_rest_on_the_table(record):
    r, out = record
    mesh = trimesh.load(out / r["mesh_obj"], force="mesh")
    obj = SimObject(out / "objects" / "cracker_box" / "assets")
    s = states.object_states(r, obj, resting=60, perturbed=60, rng=np.random.default_rng(0))
    assert len(s.T_world_obj) == len(s.dbar) == len(s.kind) and (s.kind == 1).sum() == 60
    assert (s.kind == 0).sum() >= 50  # most random drops come to rest within 2 s
    assert np.abs(lowest_point(mesh, s.T_world_obj)).max() < 0.004
    assert (s.dbar < 0.1).mean() > 0.05 and (s.dbar > 0.3).mean() > 0.3
    # the label's grasp is the nearest reference's, carried by the object to where it is now
    expected = s.T_world_obj @ r["ref_T_obj_grasp"].astype(np.float64)[s.nearest]
    np.testing.assert_allclose(s.T_world_grasp, expected, atol=1e-9)
    again = states.object_states(r, obj, resting=60, perturbed=60, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(again.T_world_obj, s.T_world_obj)
