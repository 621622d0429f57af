"""Cut the empty part off convex hulls that span a curved thin wall.

A hull of a patch of a bowl's 1 mm wall also holds the lens between the patch's rim and its
concave side, which is thicker than the wall itself once the patch is a few centimetres wide; 64
such hulls hold 2.6 times the bowl's volume (BENCHMARKS.md, issue 2). Each hull is therefore cut
by pairs of parallel planes: along a few directions of the hull, the slab that keeps the most
mesh volume for the least empty volume, found on points sampled inside the hull. The result is
still convex and still follows the wall (within about the patch's sagitta), but it no longer
contains all of the mesh, so the decomposition tries it only where plain hulls miss the target.
"""

from __future__ import annotations

from dataclasses import dataclass

import manifold3d
import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from gomp_data.assets.fidelity import union_volume


@dataclass(frozen=True)
class TrimParams:
    empty_weights: tuple[float, float] = (0.1, 2.0)
    """Range searched for the cost of keeping a unit of empty volume against the gain of keeping a
    unit of mesh volume (a layer of a hull is kept while at least w / (1 + w) of it is mesh).
    The weight that leaves the mesh's own volume differs by object: 0.4 for the plate, 0.7 for
    the bowl (BENCHMARKS.md), so it is searched, by bisection on its logarithm."""
    search_steps: int = 6
    volume_ratio: float = 1.05
    """The search aims at this union volume over mesh volume: a little over the mesh's own, since
    the fidelity bound below (0.95) is nearer to 1 than the one above (1.25)."""
    volume_tolerance: float = 0.04
    """...and stops once the trimmed union's volume ratio is within this of it."""
    samples_per_hull: int = 2000
    max_cuts: int = 4
    """Slabs per hull; each is along the best of the hull's principal axes and largest faces."""
    min_gain: float = 0.02
    """Stop cutting a hull when a slab would gain less weight than this times its remaining samples."""

    def to_dict(self) -> dict:
        return vars(self) | {"empty_weights": list(self.empty_weights)}

    @classmethod
    def from_dict(cls, d: dict) -> "TrimParams":
        return cls(**(d | {"empty_weights": tuple(d.get("empty_weights", cls.empty_weights))}))


def sample_in_hull(points: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Points uniformly distributed inside the convex hull of `points` (tetrahedra fanned from
    the centroid, chosen by volume, then a uniform point in each by folding the unit cube)."""
    hull = ConvexHull(points)
    centre = points[hull.vertices].mean(axis=0)
    edges = points[hull.simplices] - centre
    volume = np.abs(np.einsum("ij,ij->i", edges[:, 0], np.cross(edges[:, 1], edges[:, 2])))
    tetra = rng.choice(len(edges), count, p=volume / volume.sum())
    s, t, u = rng.random((3, count))
    fold = s + t > 1.0
    s[fold], t[fold] = 1.0 - s[fold], 1.0 - t[fold]
    fold = t + u > 1.0
    t[fold], u[fold] = 1.0 - u[fold], 1.0 - s[fold] - t[fold]
    fold = s + t + u > 1.0
    s[fold], u[fold] = 1.0 - t[fold] - u[fold], s[fold] + t[fold] + u[fold] - 1.0
    e = edges[tetra]
    return centre + s[:, None] * e[:, 0] + t[:, None] * e[:, 1] + u[:, None] * e[:, 2]


def best_slab(projection: np.ndarray, weight: np.ndarray) -> tuple[float, float, float]:
    """The interval of `projection` whose points' weights sum highest (maximum subarray over the
    points in projection order): returns that sum and the interval's ends."""
    order = np.argsort(projection)
    prefix = np.concatenate([[0.0], np.cumsum(weight[order])])
    lowest_before = np.minimum.accumulate(prefix[:-1])
    end = int(np.argmax(prefix[1:] - lowest_before))
    start = int(np.argmin(prefix[: end + 1]))
    return float(prefix[end + 1] - prefix[start]), float(projection[order[start]]), float(projection[order[end]])


def _directions(vertices: np.ndarray) -> np.ndarray:
    """Candidate slab normals: the principal axes of the hull's vertices and its four largest faces' normals."""
    hull = ConvexHull(vertices)
    axes = np.linalg.svd(vertices - vertices.mean(axis=0), full_matrices=False)[2]
    corners = vertices[hull.simplices]
    area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    return np.vstack([axes, hull.equations[np.argsort(-area, kind="stable")[:4], :3]])


def _vertices(solid: manifold3d.Manifold) -> np.ndarray:
    return np.asarray(solid.to_mesh().vert_properties[:, :3], dtype=np.float64)


def trim_hull(
    vertices: np.ndarray, points: np.ndarray, in_mesh: np.ndarray, empty_weight: float, params: TrimParams
) -> np.ndarray | None:
    """The hull of `vertices` cut down to the slabs that keep its mesh part; None when the hull
    keeps no more mesh than it wastes, so that dropping it is better than any cut."""
    weight = np.where(in_mesh, 1.0, -empty_weight)
    solid = manifold3d.Manifold.hull_points(vertices)
    for _ in range(params.max_cuts):
        try:
            directions = _directions(_vertices(solid))
        except QhullError:  # cut so thin that qhull sees it flat: no volume to collide with
            return None
        best = max(((*best_slab(points @ d, weight), d) for d in directions), key=lambda c: c[0])
        kept, low, high, direction = best
        if kept <= 0.0:
            return None
        if kept - weight.sum() < params.min_gain * len(weight):
            break
        solid = solid.trim_by_plane(direction, low).trim_by_plane(-direction, -high)
        if solid.volume() <= 1e-12:  # a slab as thin as one sample: nothing worth a hull
            return None
        inside = (points @ direction >= low) & (points @ direction <= high)
        points, weight = points[inside], weight[inside]
    return _vertices(solid)


def trim_hulls(
    mesh: trimesh.Trimesh, hulls: list[np.ndarray], params: TrimParams = TrimParams(), seed: int = 0
) -> list[np.ndarray]:
    """Each hull (as its vertices) trimmed against the watertight `mesh`, with the empty-volume
    weight whose trimmed union's volume comes closest to `volume_ratio` of the mesh's;
    deterministic for a seed.
    Hulls that hold more empty space than mesh are dropped. Inside-the-mesh tests are trimesh's
    ray tests (Embree where installed): manifold3d 3.5, which constraints.txt pins, has no
    winding numbers."""
    if not hulls:
        return []
    rng = np.random.default_rng(seed)
    samples = [sample_in_hull(h, params.samples_per_hull, rng) for h in hulls]
    in_mesh = mesh.contains(np.concatenate(samples))
    bounds = np.cumsum([0] + [len(s) for s in samples])
    parts = [(h, s, in_mesh[a:b]) for h, s, a, b in zip(hulls, samples, bounds[:-1], bounds[1:])]
    low, high = np.log(params.empty_weights)
    best, best_error = [], np.inf
    for _ in range(params.search_steps):
        weight = float(np.exp((low + high) / 2.0))
        trimmed = [t for t in (trim_hull(*part, weight, params) for part in parts) if t is not None]
        ratio = union_volume(trimmed) / float(mesh.volume) if trimmed else 0.0
        if abs(ratio - params.volume_ratio) < best_error:
            best, best_error = trimmed, abs(ratio - params.volume_ratio)
        if best_error <= params.volume_tolerance:
            break
        low, high = (np.log(weight), high) if ratio > params.volume_ratio else (low, np.log(weight))
    return best
