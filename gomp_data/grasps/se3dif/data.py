"""Training data for the sampler: per object, a surface cloud, the annotator's successful grasps
and signed-distance samples, read from a build folder's `assets` and `grasps` artifacts."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from gomp_data.files import sha256_file
from gomp_data.grasps.artifacts import load_grasps, load_summary

CLOUD_POINTS = 4096
"""Surface points kept per object; each training step reads a random subset."""
SDF_NEAR, SDF_FAR = 1500, 500
"""Signed-distance samples near the surface (σ = 1 cm) and in the box around it (3 cm margin)."""


@dataclass(frozen=True)
class ObjectData:
    object_id: str
    cloud: np.ndarray
    """(CLOUD_POINTS, 6) area-uniform surface points (m) and their outward normals, object frame."""
    grasps: np.ndarray
    """(N, 4, 4) the annotator's successful grasps, object frame."""
    sdf_points: np.ndarray
    sdf: np.ndarray
    """Signed distance at sdf_points (m), positive outside."""
    hashes: dict[str, str]


def surface_cloud(mesh: trimesh.Trimesh, rng: np.random.Generator, points: int = CLOUD_POINTS) -> np.ndarray:
    """(points, 6): area-uniform surface points and their face normals (the sampler's input)."""
    xyz, faces = trimesh.sample.sample_surface(mesh, points, seed=int(rng.integers(2**31)))
    return np.concatenate([xyz, mesh.face_normals[faces]], axis=1)


def normalised_cloud(cloud: np.ndarray, centre: np.ndarray, scale: float) -> np.ndarray:
    """An oriented cloud in the model's units: points centred and scaled, normals as they are."""
    return np.concatenate([scale * (cloud[:, :3] - centre), cloud[:, 3:]], axis=1)


def signed_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Positive outside: the closest-point distance, signed by containment (trimesh's own
    `signed_distance` is positive inside and 2× slower)."""
    _, distance, _ = trimesh.proximity.closest_point(mesh, points)
    return np.where(mesh.contains(points), -distance, distance)


def annotated_objects(build: Path, min_successes: int = 1) -> list[str]:
    """Objects of a build whose grasps the analytic annotator labelled, with at least
    `min_successes` successes (a sampler's own labels are not training data for it)."""
    ids = []
    for folder in sorted(Path(build).glob("objects/*/grasps")):
        summary = load_summary(folder)
        if summary.sampler == "analytic" and summary.successes >= min_successes:
            ids.append(folder.parent.name)
    return ids


def load_object(build: Path, object_id: str, rng: np.random.Generator) -> ObjectData:
    folder = Path(build) / "objects" / object_id
    mesh = trimesh.load(folder / "assets" / "mesh.obj", force="mesh", process=False)
    labels = load_grasps(folder / "grasps")
    good = labels["success"] & ~labels["collision"]
    cloud = surface_cloud(mesh, rng)
    near = cloud[rng.integers(len(cloud), size=SDF_NEAR), :3] + rng.normal(0.0, 0.01, (SDF_NEAR, 3))
    low, high = mesh.bounds[0] - 0.03, mesh.bounds[1] + 0.03
    points = np.concatenate([near, rng.uniform(low, high, (SDF_FAR, 3))])
    return ObjectData(object_id, cloud, labels["T_obj_grasp"][good], points, signed_distance(mesh, points), label_hashes(folder))


def label_hashes(folder: Path) -> dict[str, str]:
    """What an object's training data is read from, by sha256: its mesh and its grasp labels (a
    trained model records them, and a resumed run must find them unchanged)."""
    meta = json.loads((folder / "assets" / "meta.json").read_text())
    return {"mesh_sha256": meta["mesh_sha256"], **{f"{n}.npy": sha256_file(folder / "grasps" / f"{n}.npy")
                                                   for n in ("T_obj_grasp", "collision", "success")}}
