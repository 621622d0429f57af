"""How well a set of convex hulls stands in for a mesh as collision geometry.

Two numbers, both measured against the repaired full-resolution mesh: the volume of the union
of hulls over the mesh volume, and the distance from the union's outer surface to the mesh
surface (95th percentile). The outer surface is sampled as points on a hull that lie inside no
other hull; `inside_tolerance` treats points within that distance of another hull as inside, so
the touching cut faces between neighbouring hulls do not count as outer surface.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import manifold3d
import numpy as np
import trimesh
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class FidelityTarget:
    volume_ratio_min: float = 0.95
    volume_ratio_max: float = 1.25
    surface_p95_max: float = 0.005


@dataclass(frozen=True)
class Fidelity:
    volume_ratio: float
    surface_p95: float
    surface_max: float
    samples: int

    def meets(self, target: FidelityTarget) -> bool:
        return (
            target.volume_ratio_min <= self.volume_ratio <= target.volume_ratio_max
            and self.surface_p95 <= target.surface_p95_max
        )

    def excess(self, target: FidelityTarget) -> float:
        """How far outside the target, in units of the target's own tolerances (0 when met)."""
        over = (self.volume_ratio - 1.0) / (target.volume_ratio_max - 1.0)
        under = (1.0 - self.volume_ratio) / (1.0 - target.volume_ratio_min)
        dist = self.surface_p95 / target.surface_p95_max
        return max(over, under, dist, 1.0) - 1.0

    def to_dict(self) -> dict:
        return asdict(self)


def hull_planes(hull: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals n and offsets c with n·x + c <= 0 inside the hull."""
    normals = hull.face_normals
    return normals, -np.einsum("ij,ij->i", normals, hull.triangles[:, 0])


def union_solid(hulls: list[np.ndarray]) -> manifold3d.Manifold:
    """The union of the convex hulls of point sets as one manifold3d solid (overlaps counted once)."""
    solids = [manifold3d.Manifold.hull_points(np.asarray(h, dtype=np.float64)) for h in hulls]
    return manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add)


def union_volume(hulls: list[np.ndarray]) -> float:
    """Exact volume of the union of the convex hulls of point sets."""
    return float(union_solid(hulls).volume())


def outer_surface_samples(
    hulls: list[trimesh.Trimesh], count: int, seed: int, inside_tolerance: float = 1e-3
) -> np.ndarray:
    """Points on the union's outer surface, spread over hulls in proportion to their area."""
    areas = np.array([h.area for h in hulls])
    planes = [hull_planes(h) for h in hulls]
    kept = []
    for i, hull in enumerate(hulls):
        k = max(16, int(round(count * areas[i] / areas.sum())))
        points, _ = trimesh.sample.sample_surface(hull, k, seed=seed + i)
        inside = np.zeros(len(points), dtype=bool)
        for j, (normals, offsets) in enumerate(planes):
            if j != i:
                inside |= (points @ normals.T + offsets < inside_tolerance).all(axis=1)
        kept.append(points[~inside])
    return np.concatenate(kept)


class SurfaceDistance:
    """Unsigned distance to a mesh surface, built once per mesh and reused across attempts.

    A k-d tree over dense surface samples gives an upper bound u on each distance (at most about
    one sample spacing too large); points whose bound exceeds `exact_above` get the exact
    point-to-triangle distance, which is slow for far points, so few pay for it. The result
    is exact where a target can be missed and a slight overestimate below.
    """

    def __init__(self, mesh: trimesh.Trimesh, samples: int = 60000, seed: int = 0, exact_above: float = 1e-3):
        self.exact_above = exact_above
        points, _ = trimesh.sample.sample_surface(mesh, samples, seed=seed)
        self.tree = cKDTree(points)
        self.triangles = np.asarray(mesh.triangles)
        centroids = self.triangles.mean(axis=1)
        radius = np.linalg.norm(self.triangles - centroids[:, None], axis=2).max(axis=1)
        # Triangles grouped by size, each group searched within its own largest radius: a few long
        # triangles (scans of flat lids have some) would otherwise widen every query.
        tier = np.ceil(np.log2(np.maximum(radius / max(float(np.median(radius)), 1e-12), 1.0)) / 2.0)
        self.groups = [
            (np.flatnonzero(tier == t), cKDTree(centroids[tier == t]), float(radius[tier == t].max()))
            for t in np.unique(tier)
        ]
        """(triangle indices, k-d tree of their centroids, their largest centroid-to-corner distance)"""

    def __call__(self, points: np.ndarray, exact: bool = True) -> np.ndarray:
        distance, _ = self.tree.query(points)
        if exact:
            far = np.flatnonzero(distance > self.exact_above)
            for start in range(0, len(far), 256):  # 256 points at a time bound the candidate pairs
                chunk = far[start : start + 256]
                distance[chunk] = self._exact(points[chunk], distance[chunk])
        return distance

    def _exact(self, points: np.ndarray, bound: np.ndarray) -> np.ndarray:
        """Exact distances, given upper bounds: a triangle can hold a point within `bound` only
        if its centroid is within `bound` plus the triangle's radius, so only those are measured."""
        owners, indices = [], []
        for members, tree, reach in self.groups:
            candidates = tree.query_ball_point(points, bound + reach)
            owners.append(np.repeat(np.arange(len(points)), [len(c) for c in candidates]))
            indices.append(members[np.concatenate(candidates).astype(np.int64)])
        owner = np.concatenate(owners)
        triangles = self.triangles[np.concatenate(indices)]
        closest = trimesh.triangles.closest_point(triangles, points[owner])
        squared = np.full(len(points), np.inf)
        np.minimum.at(squared, owner, np.einsum("ij,ij->i", points[owner] - closest, points[owner] - closest))
        return np.minimum(np.sqrt(squared), bound)


def measure(
    mesh: trimesh.Trimesh,
    hulls: list[trimesh.Trimesh],
    samples: int = 4000,
    seed: int = 0,
    distance: SurfaceDistance | None = None,
    target: FidelityTarget | None = None,
) -> Fidelity:
    """Volume ratio and outer-surface distance of `hulls` against the watertight `mesh`.

    When a `target` is given and the volume ratio already misses it, the distances stay k-d tree
    upper bounds: the exact pass is slow for hulls far from the surface and cannot change the verdict.
    """
    volume_ratio = union_volume([h.vertices for h in hulls]) / float(mesh.volume)
    exact = target is None or target.volume_ratio_min <= volume_ratio <= target.volume_ratio_max
    points = outer_surface_samples(hulls, samples, seed)
    d = (distance or SurfaceDistance(mesh, seed=seed))(points, exact=exact)
    return Fidelity(
        volume_ratio=volume_ratio,
        surface_p95=float(np.percentile(d, 95)),
        surface_max=float(d.max()),
        samples=int(len(points)),
    )
