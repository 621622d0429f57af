"""The MJCF and USD writers on real small objects: MuJoCo and pxr read back what was meant."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh
from pxr import Usd, UsdGeom, UsdPhysics
from scipy.spatial.transform import Rotation

from gomp_data.assets.mjcf import write_mjcf
from gomp_data.assets.usd import prim_name, write_usd

DENSITY = 700.0


@dataclass
class Obj:
    object_id: str
    folder: Path
    mesh: trimesh.Trimesh
    hulls: list[trimesh.Trimesh]
    mass: float
    com: np.ndarray
    inertia: np.ndarray


def _box(extents, centre) -> trimesh.Trimesh:
    return trimesh.creation.box(extents, transform=trimesh.transformations.translation_matrix(centre))


def _parts(kind: str) -> list[trimesh.Trimesh]:
    if kind == "box":  # 0.06 x 0.12 x 0.05 split into two half boxes along y
        return [_box((0.06, 0.06, 0.05), (0, -0.03, 0)), _box((0.06, 0.06, 0.05), (0, 0.03, 0))]
    # an L, turned so that every off-diagonal inertia term is non-zero
    return [_box((0.08, 0.04, 0.02), (0, 0, 0)), _box((0.02, 0.04, 0.06), (0.05, 0, 0.02))]


def _make_object(tmp_path: Path, kind: str, object_id: str) -> Obj:
    parts = _parts(kind)
    mesh = trimesh.boolean.union(parts, engine="manifold")
    turn = np.eye(4) if kind == "box" else trimesh.transformations.euler_matrix(0.3, -0.5, 0.9)
    mesh.apply_transform(turn)
    shift = trimesh.transformations.translation_matrix(-mesh.center_mass)
    mesh.apply_transform(shift)
    hulls = [p.copy().apply_transform(shift @ turn) for p in parts]
    mesh.density = DENSITY
    folder = tmp_path / object_id
    (folder / "hulls").mkdir(parents=True)
    mesh.export(folder / "mesh.obj")
    for k, hull in enumerate(hulls):
        hull.export(folder / "hulls" / f"hull_{k:03d}.obj")
    return Obj(object_id, folder, mesh, hulls, float(mesh.mass), np.array(mesh.center_mass),
               np.array(mesh.moment_inertia))


@pytest.fixture(params=[("box", "002_master_chef_can"), ("L", "065-a_cups")], ids=["box", "L"])
def obj(request, tmp_path) -> Obj:
    return _make_object(tmp_path, *request.param)


def _write_mjcf(obj: Obj, name: str = "object.xml") -> Path:
    path = obj.folder / name
    hull_files = [f"hulls/hull_{k:03d}.obj" for k in range(len(obj.hulls))]
    write_mjcf(path, obj.object_id, "mesh.obj", hull_files, obj.mass, obj.com, obj.inertia,
               [h.volume for h in obj.hulls])
    return path


def _write_usd(obj: Obj, name: str = "object.usd") -> Path:
    path = obj.folder / name
    write_usd(path, obj.object_id, obj.mesh, obj.hulls, obj.mass, obj.com, obj.inertia)
    return path


def _rot_wxyz(q) -> np.ndarray:
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def test_mjcf_mass_properties(obj: Obj):
    model = mujoco.MjModel.from_xml_path(str(_write_mjcf(obj)))
    assert model.body_mass[1] == pytest.approx(obj.mass, rel=1e-9)
    np.testing.assert_allclose(model.body_ipos[1], obj.com, atol=1e-12)
    eig = np.linalg.eigvalsh(obj.inertia)
    np.testing.assert_allclose(np.sort(model.body_inertia[1]), eig, rtol=1e-6)
    # the principal frame MuJoCo chose reproduces the full tensor (catches a wrong
    # fullinertia order, which would still be a valid tensor)
    r = _rot_wxyz(model.body_iquat[1])
    np.testing.assert_allclose(r @ np.diag(model.body_inertia[1]) @ r.T, obj.inertia,
                               atol=1e-6 * eig.max())


def test_mjcf_geoms(obj: Obj):
    spec = mujoco.MjSpec.from_file(str(_write_mjcf(obj)))
    model = spec.compile()
    visual = model.geom("visual").id
    assert spec.geom("visual").mass == 0.0
    assert model.geom_contype[visual] == 0 and model.geom_conaffinity[visual] == 0
    assert model.geom_group[visual] == 2
    hulls = [g for g in spec.geoms if g.name.startswith("hull_")]
    assert len(hulls) == len(obj.hulls) == model.ngeom - 1
    assert sum(g.mass for g in hulls) == obj.mass
    assert all(model.geom_group[model.geom(g.name).id] == 3 for g in hulls)
    assert model.joint(f"{obj.object_id}_free").type == mujoco.mjtJoint.mjJNT_FREE


def test_mjcf_hull_masses_give_the_body(obj: Obj):
    """With inertia from geoms the hulls alone give the mesh's mass and inertia (they do not
    overlap here and share one density), and the visual geom adds nothing."""
    spec = mujoco.MjSpec.from_file(str(_write_mjcf(obj)))
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE
    model = spec.compile()
    assert model.body_mass[1] == pytest.approx(obj.mass, rel=1e-9)
    np.testing.assert_allclose(np.sort(model.body_inertia[1]), np.linalg.eigvalsh(obj.inertia),
                               rtol=1e-5)


def test_mjcf_object_settles_on_a_plane(obj: Obj):
    spec = mujoco.MjSpec.from_file(str(_write_mjcf(obj)))
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.01])
    spec.body(obj.object_id).pos = [0, 0, 0.1]
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=1500)
    pts = obj.mesh.vertices @ data.xmat[1].reshape(3, 3).T + data.xpos[1]
    assert abs(pts[:, 2].min()) < 2e-3
    assert np.linalg.norm(data.qvel) < 1e-2


def test_mjcf_is_deterministic(obj: Obj):
    assert _write_mjcf(obj).read_bytes() == _write_mjcf(obj, "again.xml").read_bytes()


def test_usd_stage(obj: Obj):
    stage = Usd.Stage.Open(str(_write_usd(obj)))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdPhysics.GetStageKilogramsPerUnit(stage) == 1.0
    root = stage.GetDefaultPrim()
    assert root.GetName() == prim_name(obj.object_id)
    assert root.GetAttribute("gomp:objectId").Get() == obj.object_id
    assert root.HasAPI(UsdPhysics.RigidBodyAPI) and root.HasAPI(UsdPhysics.MassAPI)


def test_usd_mass(obj: Obj):
    stage = Usd.Stage.Open(str(_write_usd(obj)))  # prims expire with their stage
    mass_api = UsdPhysics.MassAPI(stage.GetDefaultPrim())
    assert mass_api.GetMassAttr().Get() == pytest.approx(obj.mass, rel=1e-6)
    np.testing.assert_allclose(mass_api.GetCenterOfMassAttr().Get(), obj.com, atol=1e-7)
    moments = np.array(mass_api.GetDiagonalInertiaAttr().Get())
    np.testing.assert_allclose(np.sort(moments), np.linalg.eigvalsh(obj.inertia), rtol=1e-6)
    q = mass_api.GetPrincipalAxesAttr().Get()
    r = _rot_wxyz([q.GetReal(), *q.GetImaginary()])
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(r @ np.diag(moments) @ r.T, obj.inertia, atol=1e-6 * moments.max())


def test_usd_meshes(obj: Obj):
    stage = Usd.Stage.Open(str(_write_usd(obj)))
    root = stage.GetDefaultPrim()
    visual = root.GetChild("visual")
    assert visual.IsA(UsdGeom.Mesh) and not visual.HasAPI(UsdPhysics.CollisionAPI)
    assert len(UsdGeom.Mesh(visual).GetPointsAttr().Get()) == len(obj.mesh.vertices)
    hulls = root.GetChild("collisions").GetChildren()
    assert [h.GetName() for h in hulls] == [f"hull_{k:03d}" for k in range(len(obj.hulls))]
    for prim, hull in zip(hulls, obj.hulls):
        assert prim.HasAPI(UsdPhysics.CollisionAPI) and prim.HasAPI(UsdPhysics.MeshCollisionAPI)
        approx = UsdPhysics.MeshCollisionAPI(prim).GetApproximationAttr().Get()
        assert approx == UsdPhysics.Tokens.convexHull
        mesh = UsdGeom.Mesh(prim)
        assert mesh.GetPurposeAttr().Get() == UsdGeom.Tokens.guide
        np.testing.assert_allclose(np.array(mesh.GetPointsAttr().Get()), hull.vertices, atol=1e-7)
        assert list(mesh.GetFaceVertexIndicesAttr().Get()) == hull.faces.reshape(-1).tolist()


def test_usd_is_binary_and_deterministic(obj: Obj):
    first = _write_usd(obj).read_bytes()
    assert first.startswith(b"PXR-USDC")
    assert first == _write_usd(obj, "again.usd").read_bytes()
    assert not [p for p in obj.folder.iterdir() if p.name.startswith(".")]
