"""An object's rotational symmetries, and references closed under them.

A reference is a pose of the object, and the field's D compares poses by bounding-box keypoints.
For an object that looks the same turned about an axis (a cup, a can, a duplo brick), poses that
differ by such a turn are one physical state: the same surface in the same place, graspable by
the same grasp. Without them the success test asks, say, a cup standing upright to be turned to
within 15° of a reference's angle about its own axis, which no push can tell apart and few
pushes can achieve (a round wall gives a push almost no torque). So the graspable set of a
symmetric object is its references moved by each symmetry: same keypoints, more references.

The symmetries are found from the object's surface. A turn about an axis through the surface's
area-weighted centroid is a symmetry when an area-uniform surface sample, turned, lies on the
surface about as closely as a second, independent sample does (`TOLERANCE`). Candidate axes are
the direction where a quarter turn fits best (a round or four-fold axis) and those where a half
turn does (every even-order axis passes one: a can's diameters as well as its axis), searched
over the sphere and refined; principal axes of inertia will not do, since a squat cup's
three moments are nearly equal and leave its eigenvectors 10–20° off its axis. The axis of
highest order is kept with, after a round axis, one flip across it, or, after a discrete one,
the other discrete axes; an axis whose every tested angle passes is round, represented by turns
of `CONTINUOUS_STEP`.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import trimesh
from scipy.optimize import minimize
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from gomp_data.files import atomic_path, canonical_json, sha256_file
from gomp_data.poses import rotation_angle

SAMPLES = 3000
"""Surface samples compared (two independent sets)."""
TOLERANCE = 0.007
"""A turned sample may lie this much farther (the `QUANTILE` of its nearest-neighbour distances,
as a share of the bounding-box diagonal) from the second sample than the unturned one does. The
scanned YCB cups' worst turns are cup e's: 0.65% at 133° (the round test) and 0.69% at 180° (the
search's filter); the mug's nearest false one is 0.80%. Thin margins on both sides
(BENCHMARKS.md, issue 18, "Symmetric objects")."""
QUANTILE = 0.95
"""The nearest-neighbour distance compared is this quantile, not the mean: a mug's handle is a
few per cent of its surface, and a turn that moves only it hardly moves the mean."""
DIRECTIONS = 300
"""Axis directions searched over the half sphere (about 8° apart)."""
CANDIDATES = 4
"""Best-fitting directions refined (one for the quarter turn, the rest for the half turn), each
at least `SEPARATION` from the others."""
SEPARATION = 20.0
"""Degrees: two axes nearer than this count as one."""
ORDERS = (6, 4, 3, 2)
"""Discrete orders tried about an axis after the continuous test fails (largest first)."""
CONTINUOUS_TEST = (23.0, 47.0, 90.0, 133.0)
"""Angles (degrees) that must all pass for an axis to count as round: 23° and 47° are no small
order's turns, so an axis of discrete symmetry fails them."""
CONTINUOUS_STEP = 20.0
"""A round axis's turns (degrees): every angle is within 10° of one, which leaves 5° of the
success test's 15° for the rest of the pose."""


class _Fit:
    """How well a turned surface sample lies on the surface: the excess `QUANTILE` nearest-neighbour
    distance over an independent sample's, as a share of the bounding-box diagonal."""

    def __init__(self, mesh: trimesh.Trimesh, seed: int) -> None:
        self.points = trimesh.sample.sample_surface(mesh, SAMPLES, seed=seed)[0]
        self.other = cKDTree(trimesh.sample.sample_surface(mesh, SAMPLES, seed=seed + 1)[0])
        self.centre = (mesh.triangles_center * mesh.area_faces[:, None]).sum(0) / mesh.area  # exact, on every axis
        self.diagonal = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
        self.baseline = np.quantile(self.other.query(self.points)[0], QUANTILE)

    def __call__(self, axis: np.ndarray, degrees: float, coarse: bool = False) -> float:
        """The fit of a turn by `degrees` about `axis`; `coarse`: on a fifth of the sample, for the search."""
        points = self.points[::5] if coarse else self.points
        axis = axis / np.linalg.norm(axis)
        turned = Rotation.from_rotvec(np.radians(degrees) * axis).apply(points - self.centre) + self.centre
        return (np.quantile(self.other.query(turned)[0], QUANTILE) - self.baseline) / self.diagonal


def symmetries(mesh: trimesh.Trimesh, seed: int = 0, tolerance: float = TOLERANCE) -> np.ndarray:
    """The object's rotational symmetries as rigid motions of its own frame [S,4,4], the identity
    first: the turns about its axes through the surface's centroid, and their products."""
    fit = _Fit(mesh, seed)
    axes = [a for a in _candidate_axes(fit) if fit(a, 180.0) < tolerance or fit(a, 120.0) < tolerance]
    found = sorted(((a, _axis_angles(a, fit, tolerance)) for a in axes), key=lambda f: -len(f[1]))
    found = [f for f in found if f[1]]
    if not found:
        return np.eye(4)[None]
    primary, angles = found[0]
    generators = [[_turn(primary, a, fit.centre) for a in angles]]
    if len(angles) == round(360.0 / CONTINUOUS_STEP) - 1:  # round: one flip exactly across it, if any
        for axis, _ in found[1:]:
            across = axis - (axis @ primary) * primary
            if np.linalg.norm(across) > 0.9 and fit(across, 180.0) < tolerance:
                generators.append([_turn(across / np.linalg.norm(across), 180.0, fit.centre)])
                break
    else:
        generators += [[_turn(a, d, fit.centre) for d in ds] for a, ds in found[1:]]
    return _closure(generators)


def cached_symmetries(mesh: trimesh.Trimesh, mesh_file: Path, folder: Path) -> np.ndarray:
    """`symmetries` of `mesh` (read from `mesh_file`), from `folder` where the same file and
    search settings found them before: the search costs about 2 s an object, and every
    environment with symmetric references would pay it at its start."""
    key = canonical_json({"mesh": sha256_file(mesh_file), "samples": SAMPLES, "tolerance": TOLERANCE,
                          "quantile": QUANTILE, "step": CONTINUOUS_STEP})
    path = Path(folder) / f"{hashlib.sha256(key.encode()).hexdigest()[:16]}.npy"
    if path.exists():
        return np.load(path)
    found = symmetries(mesh)
    with atomic_path(path, suffix=".npy") as partial:
        np.save(partial, found)
    return found


def _candidate_axes(fit: _Fit) -> list[np.ndarray]:
    """The directions where a quarter turn fits best (round and four-fold axes) and where a half
    turn does (every even-order axis: a can's every diameter as well as its axis, so the quarter
    turn's are taken first), searched over the half sphere at a coarse sample and refined."""
    k = np.arange(DIRECTIONS) + 0.5
    z = k / DIRECTIONS  # a Fibonacci lattice on the upper half sphere
    phi = np.pi * (1 + 5 ** 0.5) * k
    grid = np.stack([np.sqrt(1 - z ** 2) * np.cos(phi), np.sqrt(1 - z ** 2) * np.sin(phi), z], 1)
    chosen: list[tuple[np.ndarray, float]] = []
    for degrees, count in ((90.0, 1), (180.0, CANDIDATES - 1)):
        errors = np.array([fit(d, degrees, coarse=True) for d in grid])
        for i in np.argsort(errors)[:DIRECTIONS // 4]:
            if sum(d == degrees for _, d in chosen) == count:
                break
            if _apart(grid[i], [c for c, _ in chosen]):
                chosen.append((grid[i], degrees))
    refined: list[np.ndarray] = []
    for start, degrees in chosen:
        axis = minimize(lambda a: fit(a, degrees), start, method="Nelder-Mead",
                        options={"initial_simplex": start + 0.08 * np.vstack([np.zeros(3), np.eye(3)]), "xatol": 2e-3,
                                 "fatol": 1e-6}).x
        axis /= np.linalg.norm(axis)
        if _apart(axis, refined):
            refined.append(axis)
    return refined


def _apart(axis: np.ndarray, others: list[np.ndarray]) -> bool:
    return all(abs(axis @ o) < np.cos(np.radians(SEPARATION)) for o in others)


def _axis_angles(axis: np.ndarray, fit: _Fit, tolerance: float) -> list[float]:
    """The turns (degrees) about `axis` that are symmetries, as one axis's group without the
    identity: round, or the largest of `ORDERS` that holds."""
    if all(fit(axis, a) < tolerance for a in CONTINUOUS_TEST):
        return list(np.arange(CONTINUOUS_STEP, 360.0, CONTINUOUS_STEP))
    for order in ORDERS:
        if fit(axis, 360.0 / order) < tolerance:
            return [360.0 * k / order for k in range(1, order)]
    return []


def _turn(axis: np.ndarray, degrees: float, centre: np.ndarray) -> np.ndarray:
    """The rigid motion turning the object frame by `degrees` about `axis` through `centre`."""
    M = np.eye(4)
    M[:3, :3] = Rotation.from_rotvec(np.radians(degrees) * axis).as_matrix()
    M[:3, 3] = centre - M[:3, :3] @ centre
    return M


def _closure(generators: list[list[np.ndarray]]) -> np.ndarray:
    """Every product of one turn per axis (identity allowed), near-duplicates removed: the group
    when the axes' turns close under products, as a round axis with a flip, or a box's half turns."""
    group = [np.eye(4)]
    for turns in generators:
        group = [g @ t for g in group for t in [np.eye(4), *turns]]
    unique: list[np.ndarray] = []
    for g in group:
        if all(rotation_angle(g[:3, :3], u[:3, :3]) > np.radians(SEPARATION) / 4 for u in unique):
            unique.append(g)
    return np.stack(unique)


def symmetric_references(refs: np.ndarray, grasps: np.ndarray, group: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """References [G,4,4] and their grasps in the object frame [G,4,4], each moved by every
    symmetry [S,4,4]: [G·S,4,4] each, reference-major. Reference i under symmetry M is the pose
    T_i M, the same surface in the same place, and its grasp M⁻¹ T_obj_grasp,i is the same grasp
    in the world."""
    moved = refs[:, None] @ group[None]
    held = np.linalg.inv(group)[None] @ grasps[:, None]
    return moved.reshape(-1, 4, 4), held.reshape(-1, 4, 4)
