"""USD writer for one object, for Isaac Lab / PhysX: a rigid body with explicit mass properties.

Layout: `/<obj_id>` (default prim; RigidBodyAPI, MassAPI) with `visual` (render mesh, no
collision) and `collisions/hull_NNN` (convex hulls, CollisionAPI with the convexHull
approximation, purpose guide so renders do not show them). Z up, metres, kilograms.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import trimesh
from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics, Vt
from scipy.spatial.transform import Rotation

from gomp_data.files import atomic_path

_INVALID = re.compile(r"[^A-Za-z0-9_]")


def prim_name(object_id: str) -> str:
    """A valid prim name for any id: ids such as "002_master_chef_can" or "065-a_cups" start
    with a digit or contain '-', which USD forbids. Always prefixed, so the mapping is uniform."""
    return "obj_" + _INVALID.sub("_", object_id)


def principal_frame(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments and the quaternion (w, x, y, z) of the principal axes in the object
    frame (columns of R are the axes, so inertia = R diag(moments) Rᵀ).

    Eigenvector signs are fixed (largest component positive, then det R = +1) so that the same
    tensor always gives the same quaternion.
    """
    i = np.asarray(inertia, dtype=np.float64)
    if i.shape != (3, 3) or not np.allclose(i, i.T, rtol=1e-9, atol=0.0):
        raise ValueError(f"inertia must be a symmetric 3x3 tensor, got {i.tolist()}")
    moments, axes = np.linalg.eigh(i)
    pivots = axes[np.argmax(np.abs(axes), axis=0), np.arange(3)]
    axes = axes * np.sign(pivots)
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    w, x, y, z = Rotation.from_matrix(axes).as_quat(scalar_first=True)
    quat = np.array([w, x, y, z])
    return moments, quat if w >= 0 else -quat


def _define_mesh(stage: Usd.Stage, path: str, mesh: trimesh.Trimesh) -> UsdGeom.Mesh:
    """A polygonal (not subdivided) triangle mesh with its extent."""
    usd_mesh = UsdGeom.Mesh.Define(stage, path)
    points = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(mesh.vertices, dtype=np.float32))
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int32)
    usd_mesh.CreatePointsAttr(points)
    usd_mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, np.int32)))
    usd_mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.reshape(-1)))
    usd_mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    usd_mesh.CreateExtentAttr(UsdGeom.Mesh.ComputeExtent(points))
    return usd_mesh


def _apply_mass(prim: Usd.Prim, mass: float, com, inertia: np.ndarray) -> None:
    moments, (w, x, y, z) = principal_frame(inertia)
    mass_api = UsdPhysics.MassAPI.Apply(prim)
    mass_api.CreateMassAttr(float(mass))
    mass_api.CreateCenterOfMassAttr(Gf.Vec3f(*(float(c) for c in np.asarray(com).reshape(3))))
    mass_api.CreateDiagonalInertiaAttr(Gf.Vec3f(*(float(m) for m in moments)))
    mass_api.CreatePrincipalAxesAttr(Gf.Quatf(float(w), float(x), float(y), float(z)))


def build_stage(
    stage: Usd.Stage,
    object_id: str,
    mesh: trimesh.Trimesh,
    hulls: list[trimesh.Trimesh],
    mass: float,
    com,
    inertia: np.ndarray,
) -> None:
    """Fill an empty stage with the object's rigid body."""
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    root_path = f"/{prim_name(object_id)}"
    root = UsdGeom.Xform.Define(stage, root_path).GetPrim()
    stage.SetDefaultPrim(root)
    root.CreateAttribute("gomp:objectId", Sdf.ValueTypeNames.String, custom=True).Set(object_id)
    UsdPhysics.RigidBodyAPI.Apply(root)
    _apply_mass(root, mass, com, inertia)
    _define_mesh(stage, f"{root_path}/visual", mesh)
    UsdGeom.Xform.Define(stage, f"{root_path}/collisions")
    for k, hull in enumerate(hulls):
        usd_hull = _define_mesh(stage, f"{root_path}/collisions/hull_{k:03d}", hull)
        usd_hull.CreatePurposeAttr(UsdGeom.Tokens.guide)
        UsdPhysics.CollisionAPI.Apply(usd_hull.GetPrim())
        mesh_collision = UsdPhysics.MeshCollisionAPI.Apply(usd_hull.GetPrim())
        mesh_collision.CreateApproximationAttr(UsdPhysics.Tokens.convexHull)


def write_usd(
    path: Path,
    object_id: str,
    mesh: trimesh.Trimesh,
    hulls: list[trimesh.Trimesh],
    mass: float,
    com,
    inertia: np.ndarray,
) -> None:
    """Write `object.usd` (binary crate) to a temporary file beside `path`, then rename it."""
    stage = Usd.Stage.CreateInMemory()
    build_stage(stage, object_id, mesh, hulls, mass, com, inertia)
    with atomic_path(path, suffix=".usd") as tmp:
        if not stage.GetRootLayer().Export(str(tmp), args={"format": "usdc"}):
            raise OSError(f"USD could not write {tmp}")
