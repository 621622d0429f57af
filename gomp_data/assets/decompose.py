"""Convex decomposition under a hull budget, as few hulls as the fidelity target allows.

CoACD does the cutting; its own hull merging and hull decimation are switched off because they
dominate its run time on hollow objects (an O(n²) merge with a concavity evaluation per pair).
Instead, hulls are merged greedily by the empty volume a merge adds (cheap with qhull), and each
hull is then reduced to the vertex budget by incremental farthest-point hull construction.
The single convex hull is tried first (most scanned objects are nearly convex and CoACD would
spend seconds confirming it; its surface is measured only when its volume is within the target);
then concavity thresholds coarse to fine, until a CoACD result has overflowed the hull budget.
A CoACD run costs about the same per cut whatever the piece (BENCHMARKS.md), so the coarsest
threshold comes first and one result is made to meet the target in cheaper ways before a finer
threshold is run: its pieces merged, then kept apart, then trimmed to the mesh's walls (`trim`).
The first result that meets the fidelity target wins, otherwise the closest one is kept and
reported as missing it.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import coacd
import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from gomp_data.assets import fidelity as fid
from gomp_data.assets.repair import manifold_to_trimesh, trimesh_to_manifold
from gomp_data.assets.trim import TrimParams, trim_hulls

coacd.set_log_level("error")


@dataclass(frozen=True)
class DecompositionParams:
    """Defaults measured on the YCB set (BENCHMARKS.md): fast for solids, bounded for shells."""

    thresholds: tuple[float, ...] = (0.15, 0.1, 0.05, 0.03)
    max_overflows: int = 1
    """Stop refining once this many CoACD results exceeded the hull budget: a finer threshold
    then only adds pieces that the merge must fuse again (thin shells, BENCHMARKS.md)."""
    max_hulls: int = 64
    max_hull_vertices: int = 64
    simplify_tolerance: float = 1e-3
    """Largest manifold3d simplification before CoACD, in metres; keeps the input watertight."""
    simplify_wall_fraction: float = 0.25
    """...and at most this fraction of the mean wall thickness 2V/A, so thin shells keep their walls."""
    merge_volume_fraction: float = 0.03
    """Below the hull budget, keep merging while the added empty volume stays under this fraction
    of the mesh volume in total: fewer hulls for a few percent of volume."""
    mcts_iterations: int = 20
    mcts_nodes: int = 10
    mcts_depth: int = 2
    resolution: int = 1000
    trim: TrimParams = field(default_factory=TrimParams)
    target: fid.FidelityTarget = field(default_factory=fid.FidelityTarget)

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in ("target", "trim")}
        d["thresholds"] = list(self.thresholds)
        d["target"] = vars(self.target)
        d["trim"] = self.trim.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "DecompositionParams":
        d = dict(d)
        if "thresholds" in d:
            d["thresholds"] = tuple(d["thresholds"])
        if "target" in d:
            d["target"] = fid.FidelityTarget(**d["target"])
        if "trim" in d:
            d["trim"] = TrimParams.from_dict(d["trim"])
        return cls(**d)


@dataclass
class Decomposition:
    hulls: list[trimesh.Trimesh]
    fidelity: fid.Fidelity
    threshold: float | None
    """CoACD concavity threshold of the kept result; None when it is the single convex hull."""
    trimmed: bool
    """Whether the kept hulls were cut down to the mesh's walls (`trim`); then they no longer contain it."""
    apart: bool
    """Whether the kept hulls are CoACD's pieces merged only down to the budget, not for fewer hulls."""
    meets_target: bool
    attempts: list[dict]
    """Per attempt (a threshold; merged, apart or trimmed): hull count and fidelity (deterministic, goes into meta.json).
    A single hull screened out by its volume has only `volume_ratio` (from qhull), `surface_*` None and `samples` 0."""
    seconds: list[float]
    """Wall time per attempt (not deterministic, so kept apart from `attempts`)."""


def _volume(points: np.ndarray) -> float:
    try:
        return float(ConvexHull(points).volume)
    except QhullError:
        return 0.0


def _aabb_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Largest axis gap between two bounding boxes (negative when they overlap)."""
    return float(np.max(np.maximum(a[0] - b[1], b[0] - a[1])))


def merge_hulls(parts: list[np.ndarray], max_hulls: int, free_volume: float, touch: float = 2e-3) -> list[np.ndarray]:
    """Greedily merge the pair of touching hulls whose merged hull adds the least empty volume.

    Merging continues while there are more than `max_hulls`, or while the empty volume added by
    merges under the budget stays below `free_volume` in total. Only pairs whose bounding boxes come within `touch` are candidates,
    falling back to all pairs if that leaves nothing to merge while over budget.
    """
    points = {i: p for i, p in enumerate(parts)}
    volume = {i: _volume(p) for i, p in points.items()}
    box = {i: np.array([p.min(0), p.max(0)]) for i, p in points.items()}
    heap: list[tuple[float, int, int]] = []

    def push(i: int, j: int) -> None:
        cost = _volume(np.vstack([points[i], points[j]])) - volume[i] - volume[j]
        heapq.heappush(heap, (cost, i, j))

    def push_neighbours(i: int, any_gap: bool) -> None:
        for j in points:
            if j != i and (any_gap or _aabb_gap(box[i], box[j]) <= touch):
                push(min(i, j), max(i, j))

    for i in list(points):
        push_neighbours(i, any_gap=False)
    next_id = len(parts)
    while len(points) > 1:
        while heap and (heap[0][1] not in points or heap[0][2] not in points):
            heapq.heappop(heap)
        if not heap:
            if len(points) <= max_hulls:
                break
            for i in list(points):
                push_neighbours(i, any_gap=True)
            continue
        cost, i, j = heap[0]
        if len(points) <= max_hulls:
            if cost > free_volume:
                break
            free_volume -= max(cost, 0.0)
        heapq.heappop(heap)
        merged = np.vstack([points.pop(i), points.pop(j)])
        merged = merged[ConvexHull(merged).vertices]
        for k in (i, j):
            volume.pop(k)
            box.pop(k)
        points[next_id], volume[next_id] = merged, _volume(merged)
        box[next_id] = np.array([merged.min(0), merged.max(0)])
        push_neighbours(next_id, any_gap=False)
        next_id += 1
    return list(points.values())


def limit_vertices(points: np.ndarray, max_vertices: int) -> np.ndarray:
    """At most `max_vertices` hull vertices that keep the hull's volume.

    Vertices are chosen as quickhull stopped early (add the point farthest outside the current
    hull, so every step removes the largest deviation); the inscribed result is then scaled
    about its centroid to the original volume, since an inscribed 64-vertex sphere loses 9%.
    """
    hull = ConvexHull(points)
    points = points[hull.vertices]
    if len(points) <= max_vertices:
        return points
    chosen = list(_initial_simplex(points))
    # The hull only grows, so a point inside it stays inside: only the points still outside
    # are measured again (in index order, so ties resolve as over all points).
    candidates = np.setdiff1d(np.arange(len(points)), chosen)
    while len(chosen) < max_vertices and len(candidates):
        sub = ConvexHull(points[chosen])
        outside = _outside_distance(points[candidates], sub.equations)
        keep = outside > 1e-9
        if not keep.any():
            break
        best = int(np.argmax(outside))
        chosen.append(int(candidates[best]))
        keep[best] = False
        candidates = candidates[keep]
    reduced = points[chosen]
    centroid = reduced.mean(axis=0)
    scale = (hull.volume / ConvexHull(reduced).volume) ** (1.0 / 3.0)
    return centroid + (reduced - centroid) * scale


def _outside_distance(points: np.ndarray, equations: np.ndarray, block: int = 512) -> np.ndarray:
    """Largest signed distance of each point to the planes, in blocks that stay in cache (3 times
    faster than one product here: for round scans thousands of hull vertices meet ~120 planes)."""
    normals, offsets = equations[:, :3].T.copy(), equations[:, 3]
    # Equal blocks, never one of a single row (a matrix-vector product, which rounds differently).
    blocks = np.array_split(points, max(1, len(points) // block))
    return np.concatenate([(b @ normals + offsets).max(axis=1) for b in blocks])


def _initial_simplex(points: np.ndarray) -> list[int]:
    """Four well-spread points: the extremes along the longest axis, then farthest from line and plane."""
    axis = np.argmax(np.ptp(points, axis=0))
    a, b = int(np.argmin(points[:, axis])), int(np.argmax(points[:, axis]))
    ab = points[b] - points[a]
    line = np.linalg.norm(np.cross(points - points[a], ab), axis=1)
    c = int(np.argmax(line))
    normal = np.cross(ab, points[c] - points[a])
    d = int(np.argmax(np.abs((points - points[a]) @ normal)))
    return [a, b, c, d]


def _coacd_parts(mesh: trimesh.Trimesh, threshold: float, params: DecompositionParams, seed: int) -> list[np.ndarray]:
    result = coacd.run_coacd(
        coacd.Mesh(mesh.vertices, mesh.faces),
        threshold=threshold,
        max_convex_hull=-1,
        preprocess_mode="off",
        resolution=params.resolution,
        mcts_nodes=params.mcts_nodes,
        mcts_iterations=params.mcts_iterations,
        mcts_max_depth=params.mcts_depth,
        merge=False,
        decimate=False,
        seed=seed,
    )
    # Flat pieces (CoACD slices of thin walls) have no volume to collide with and break qhull.
    parts = [np.asarray(v, dtype=np.float64) for v, _ in result if len(v) >= 4]
    return [p for p in parts if _volume(p) > 1e-12]


class _Search:
    """One object's search for hulls: the inputs every attempt needs, and the log of attempts
    (`attempts`, `seconds`) that the kept Decomposition carries into meta.json."""

    def __init__(self, mesh: trimesh.Trimesh, params: DecompositionParams, seed: int) -> None:
        self.mesh, self.params, self.seed = mesh, params, seed
        wall = 2.0 * float(mesh.volume) / float(mesh.area)
        tolerance = min(params.simplify_tolerance, params.simplify_wall_fraction * wall)
        self.simplified = manifold_to_trimesh(trimesh_to_manifold(mesh).simplify(tolerance))
        self.free_volume = params.merge_volume_fraction * float(mesh.volume)
        self.distance = fid.SurfaceDistance(mesh, seed=seed)
        self.attempts: list[dict] = []
        self.seconds: list[float] = []

    def forget(self) -> None:
        """Drop the log: the kept result is then measured afresh."""
        self.attempts.clear()
        self.seconds.clear()

    def attempt(self, parts: list[np.ndarray], threshold: float | None, pieces: int, how: str, start: float) -> Decomposition:
        """Measure one set of hulls; `how` is "merged", "apart" or "trimmed" (the single hull counts as merged)."""
        p = self.params
        hulls = [trimesh.convex.convex_hull(limit_vertices(part, p.max_hull_vertices)) for part in parts]
        quality = fid.measure(self.mesh, hulls, seed=self.seed, distance=self.distance, target=p.target)
        ok = quality.meets(p.target)
        trimmed, apart = how == "trimmed", how == "apart"
        self.attempts.append({"threshold": threshold, "pieces": pieces, "hulls": len(hulls), "trimmed": trimmed, "apart": apart,
                              "meets_target": ok} | quality.to_dict())
        self.seconds.append(time.perf_counter() - start)
        return Decomposition(hulls, quality, threshold, trimmed, apart, ok, self.attempts, self.seconds)

    def single_hull(self, start: float, screen: bool = True) -> Decomposition | None:
        """The convex hull of the whole mesh, or None when its volume alone misses the target: then
        it is recorded by its qhull volume only, and measured at the end only if nothing met the
        target. Measuring its surface costs up to 0.4 s on scans with thousands of hull vertices."""
        points = np.asarray(self.mesh.vertices)
        volume_ratio = _volume(points) / float(self.mesh.volume)
        # 1e-3 of margin: the measured union of the reduced hull rounds the qhull volume slightly.
        if not screen or volume_ratio <= self.params.target.volume_ratio_max * (1.0 + 1e-3):
            return self.attempt([points], None, 1, "merged", start)
        self.attempts.append({"threshold": None, "pieces": 1, "hulls": 1, "trimmed": False, "apart": False, "meets_target": False,
                              "volume_ratio": volume_ratio, "surface_p95": None, "surface_max": None, "samples": 0})
        self.seconds.append(time.perf_counter() - start)
        return None

    def refinements(self, parts: list[np.ndarray], threshold: float, start: float) -> Iterator[Decomposition]:
        """Hulls from one CoACD result, cheapest first: merged; if they miss only on distance, the
        pieces kept apart (merged only where that adds no volume, or down to the budget); then
        trimmed. The caller stops at the first that meets the target."""
        params, target = self.params, self.params.target
        merged = merge_hulls(parts, params.max_hulls, self.free_volume)
        plain = self.attempt(merged, threshold, len(parts), "merged", start)
        yield plain
        if not plain.meets_target and target.volume_ratio_min <= plain.fidelity.volume_ratio <= target.volume_ratio_max:
            start = time.perf_counter()
            apart = merge_hulls(parts, params.max_hulls, 0.0)
            if len(apart) > len(merged):
                yield self.attempt(apart, threshold, len(parts), "apart", start)
        # Trimming gives up containing the mesh, so it comes last: it mends hulls that fill the
        # space beside thin curved walls, or bulge too far, before a finer threshold adds pieces.
        # It only removes volume, so it cannot mend hulls that already hold too little.
        if plain.fidelity.volume_ratio < target.volume_ratio_min:
            return
        start = time.perf_counter()
        trimmed = trim_hulls(self.mesh, [h.vertices for h in plain.hulls], params.trim, self.seed)
        if trimmed:
            yield self.attempt(trimmed, threshold, len(parts), "trimmed", start)


def _closer(candidate: Decomposition, best: Decomposition | None, target: fid.FidelityTarget) -> bool:
    """Whether `candidate` replaces `best`: it meets the target, or misses it by less."""
    return best is None or candidate.meets_target or candidate.fidelity.excess(target) < best.fidelity.excess(target)


def decompose(mesh: trimesh.Trimesh, params: DecompositionParams = DecompositionParams(), seed: int = 0) -> Decomposition:
    """Hulls for a watertight mesh centred anywhere; deterministic for a given seed."""
    search = _Search(mesh, params, seed)
    best = search.single_hull(time.perf_counter())
    screened, overflows = best is None, 0
    for threshold in params.thresholds:
        if (best is not None and best.meets_target) or overflows >= params.max_overflows:
            break
        start = time.perf_counter()
        parts = _coacd_parts(search.simplified, threshold, params, seed)
        overflows += len(parts) > params.max_hulls
        if len(parts) <= 1:
            continue  # one piece is the single hull, seen first (none: every piece was flat)
        for candidate in search.refinements(parts, threshold, start):
            if _closer(candidate, best, params.target):
                best = candidate
            if best.meets_target:
                break
    if screened and (best is None or not best.meets_target):
        # Nothing met the target: the screened single hull is measured after all, and kept if it
        # comes as close (as it was before any CoACD result could replace it).
        if best is None:
            search.forget()
        single = search.single_hull(time.perf_counter(), screen=False)
        if best is None or single.fidelity.excess(params.target) <= best.fidelity.excess(params.target):
            best = single
    assert best is not None
    return best
