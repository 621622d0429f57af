"""The arm's occlusion of the student's cameras: the arm's geoms as capsules and boxes, and which
of the observer's points they hide.

The paper's student sees the arm in its camera images, so the parts of the object behind the
hand are missing from its partial cloud. The observer (`observer.PartialClouds`) tables the
object's own occlusion once; the arm moves, so its occlusion is tested at every step: a point is
hidden from a camera when the segment from the eye to it passes through an arm geom. Spheres,
capsules and cylinders (a cylinder taken as the capsule about it) are tested as a segment within
a radius; every other geom as its bounding box (MuJoCo's `geom_aabb`), which is the geom itself
for the project's hand and a cover of a user's meshes (`--robot`). The geoms are those a camera
renders (`arm_geoms`). A geom is tested only for the cameras in whose image the rectangle about
it meets the one about the object's bounding box, which leaves out most of the arm at most
steps, and the tests run in each geom's own frame, so that a ray costs two gathers and a few
products (BENCHMARKS.md, issue 19).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

ROUND = (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER)
SEEN_GROUPS = 3
"""Geom groups 0–2 are what MuJoCo's viewer shows by default (a Menagerie arm's meshes are group
2, its collision shapes group 3): what a camera of the scene sees."""


def arm_geoms(model: mujoco.MjModel, object_body: int) -> np.ndarray:
    """The geoms a camera sees on every body but the world's and the object's: in the shown
    groups and not transparent."""
    body = model.geom_bodyid
    return np.flatnonzero((body != 0) & (body != object_body) & (model.geom_group < SEEN_GROUPS) & (model.geom_rgba[:, 3] > 0))


@dataclass(frozen=True)
class ArmPose:
    """The arm's geoms at one step in every environment (float32), round ones first: each a
    frame (the box's centre, or the capsule's middle, and axes) and its size in that frame."""

    rotations: torch.Tensor
    """Each geom's axes in the world [N,G,3,3] (columns), as MuJoCo's `geom_xmat`."""
    centres: torch.Tensor
    """Its frame's origin in the world [N,G,3]."""
    half_lengths: torch.Tensor
    """The round geoms' half lengths along their z [S] (0 for a sphere)."""
    radii: torch.Tensor
    """Their radii [S]."""
    half_sizes: torch.Tensor
    """The boxes' half extents [G-S,3]."""

    def outline(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Balls whose hull is each geom: points [N,G,8,3] and their radius [G] (a capsule's
        two axis ends, repeated, with its radius; a box's eight corners, radius 0)."""
        rounds = len(self.radii)
        axis = self.rotations[:, :rounds, :, 2] * self.half_lengths[:, None]  # [N,S,3]
        ends = self.centres[:, :rounds, None] + torch.stack([-axis, axis], dim=2).repeat(1, 1, 4, 1)
        signs = torch.tensor(list(itertools.product((-1.0, 1.0), repeat=3)))  # [8,3]
        corners = self.centres[:, rounds:, None] + torch.einsum("nbij,bkj->nbki", self.rotations[:, rounds:], signs * self.half_sizes[:, None])
        return torch.cat([ends, corners], dim=1), torch.cat([self.radii, torch.zeros(len(self.half_sizes))])


class ArmShapes:
    """What each of the arm's geoms is tested as, from one scene's model, and where each
    environment's scene numbers them (a scene with more hulls numbers them later); `pose` reads
    them from the environments' MjData."""

    def __init__(self, model: mujoco.MjModel, geoms: list[np.ndarray]) -> None:
        """`geoms`: each environment's ids of the same geoms in the same order; the first are
        `model`'s."""
        types = model.geom_type[geoms[0]]
        is_round = np.isin(types, ROUND)
        order = np.concatenate([np.flatnonzero(is_round), np.flatnonzero(~is_round)])
        self.ids = np.stack([g[order] for g in geoms])
        """Each environment's geoms, round ones first [N,G]."""
        rounds, boxes = geoms[0][is_round], geoms[0][~is_round]
        sphere = types[is_round] == mujoco.mjtGeom.mjGEOM_SPHERE
        self.half_lengths = torch.tensor(np.where(sphere, 0.0, model.geom_size[rounds, 1]), dtype=torch.float32)
        self.radii = torch.tensor(model.geom_size[rounds, 0], dtype=torch.float32)
        aabb = model.geom_aabb[boxes].reshape(-1, 2, 3)  # centre and half extents, geom frame
        self.offsets = torch.cat([torch.zeros(len(rounds), 3), torch.tensor(aabb[:, 0], dtype=torch.float32)])
        self.half_sizes = torch.tensor(aabb[:, 1], dtype=torch.float32)

    def pose(self, datas: list[mujoco.MjData]) -> ArmPose:
        """The geoms in each environment, from its MjData."""
        position = torch.tensor(np.stack([d.geom_xpos[i] for d, i in zip(datas, self.ids)]), dtype=torch.float32)
        rotation = torch.tensor(np.stack([d.geom_xmat[i] for d, i in zip(datas, self.ids)]), dtype=torch.float32)
        rotation = rotation.view(len(datas), -1, 3, 3)
        centres = position + torch.einsum("ngij,gj->ngi", rotation, self.offsets)
        return ArmPose(rotation, centres, self.half_lengths, self.radii, self.half_sizes)


def hidden(eyes: torch.Tensor, axes: torch.Tensor, points: torch.Tensor, hull: torch.Tensor, arm: ArmPose,
           among: torch.Tensor | None = None) -> torch.Tensor:
    """Which points [N,M,3] (world) the arm hides from each camera (eyes [C,3], axes [C,3,3]:
    rows forward, right, up) [N,M,C]; `hull` [N,K,3] are points whose convex hull holds them
    (the corners of the object's box); with `among` [N,M,C], only those (point, camera) pairs
    are tested (a camera's unseen points need no test), the rest False."""
    n, m, _ = points.shape
    hid = torch.zeros(n, m, len(eyes), dtype=torch.bool)
    among = torch.ones(n, m, len(eyes), dtype=torch.bool) if among is None else among
    crossing = _crossing(eyes, axes, hull, *arm.outline())  # [N,C,G]
    geom, env, camera = torch.nonzero(crossing.permute(2, 0, 1), as_tuple=True)  # by geom: round ones first
    if not len(env):
        return hid
    # each (environment, geom) pair's points and each triple's eye in the geom's frame
    pair, which = torch.unique(env * crossing.shape[2] + geom, return_inverse=True)
    pair_env, pair_geom = pair // crossing.shape[2], pair % crossing.shape[2]
    rotation, origin = arm.rotations[pair_env, pair_geom], arm.centres[pair_env, pair_geom]  # [P,3,3], [P,3]
    local_points = torch.bmm(points[pair_env] - origin[:, None], rotation)  # [P,M,3]
    local_eyes = torch.einsum("ti,tij->tj", eyes[camera] - origin[which], rotation[which])  # [T,3]
    rows = among.transpose(1, 2).contiguous()[env, camera]  # [T,M]: each triple's camera's tested points
    triple, point = torch.nonzero(rows, as_tuple=True)  # one ray per (triple, point), round geoms' first
    start, end, g = local_eyes[triple], local_points[which[triple], point], geom[triple]
    rounds = int(torch.searchsorted(g, len(arm.radii)))
    hit = torch.cat([through_capsules(start[:rounds], end[:rounds], arm.half_lengths[g[:rounds]], arm.radii[g[:rounds]]),
                     through_boxes(start[rounds:], end[rounds:], arm.half_sizes[g[rounds:] - len(arm.radii)])])
    hid[env[triple[hit]], point[hit], camera[triple[hit]]] = True
    return hid


def _crossing(eyes: torch.Tensor, axes: torch.Tensor, hull: torch.Tensor, outline: torch.Tensor,
              radii: torch.Tensor) -> torch.Tensor:
    """Whether each geom can hide part of the object (within the convex hull of `hull` [N,K,3])
    from each camera [N,C,G]: in the camera's image plane (at unit depth) the rectangle about the
    images of the geom's outline balls (points [N,G,B,3], radii [G]) meets the hull's, and the
    geom's nearest point is nearer than the hull's farthest."""
    shift = torch.einsum("ci,cji->cj", eyes, axes)
    local = torch.einsum("nki,cji->nkcj", hull, axes) - shift  # [N,K,C,3]: forward, right, up
    image = local[..., 1:] / local[..., :1].clamp_min(1e-6)
    low, high, farthest = image.amin(1), image.amax(1), local[..., 0].amax(1)  # [N,C,2], [N,C,2], [N,C]
    balls = torch.einsum("ngbi,cji->ncgbj", outline, axes) - shift[:, None, None]  # [N,C,G,B,3]
    at = balls[..., 1:] / balls[..., :1].clamp_min(1e-6)  # [N,C,G,B,2]
    nearest = balls[..., 0].amin(-1)  # [N,C,G]
    # a point within r of a ball's centre (depth f, image x) is imaged within r·√(1 + x²) / (f − r)
    # of its image; the largest x and the least f of the geom's balls bound every ball along a capsule
    reach = radii[:, None] * (1 + at.abs().amax(-2) ** 2).sqrt() / (nearest - radii).clamp_min(1e-9)[..., None]
    overlaps = ((at.amax(-2) + reach >= low[:, :, None]) & (at.amin(-2) - reach <= high[:, :, None])).all(-1)
    return (overlaps | (nearest <= radii)) & (nearest - radii < farthest[..., None])


def through_capsules(start: torch.Tensor, end: torch.Tensor, half_lengths: torch.Tensor, radii: torch.Tensor) -> torch.Tensor:
    """Whether segments start → end [R,3], in their capsule's frame, pass within its radius [R] of
    its axis (z from −half length to +half length) [R]: the closest points of two segments
    (Ericson, Real-Time Collision Detection, 5.1.9), the second along z."""
    d1 = end - start
    r = start.clone()  # from the axis's first end, (0, 0, −half length)
    r[:, 2] += half_lengths
    length = 2 * half_lengths  # the axis, (0, 0, length)
    aa, ee = (d1 * d1).sum(-1), length * length
    bb, cc, ff = d1[:, 2] * length, (d1 * r).sum(-1), r[:, 2] * length
    denominator = aa * ee - bb * bb
    s = torch.where(denominator > 1e-12, ((bb * ff - cc * ee) / denominator.clamp_min(1e-12)).clamp(0.0, 1.0), 0.0)
    t = torch.where(ee > 1e-12, (bb * s + ff) / ee.clamp_min(1e-12), 0.0)  # a sphere's axis is a point: t = 0
    s = torch.where((t <= 0) | (ee <= 1e-12), (-cc / aa).clamp(0.0, 1.0), torch.where(t > 1, ((bb - cc) / aa).clamp(0.0, 1.0), s))
    t = t.clamp(0.0, 1.0)
    gap = r + d1 * s[:, None]
    gap[:, 2] -= length * t
    return (gap * gap).sum(-1) < radii**2


def through_boxes(start: torch.Tensor, end: torch.Tensor, half_sizes: torch.Tensor) -> torch.Tensor:
    """Whether segments start → end [R,3], in their box's frame, pass through it (half extents
    [R,3] about the origin) [R]: the slab test."""
    direction = end - start
    direction = torch.where(direction.abs() < 1e-12, torch.full_like(direction, 1e-12), direction)
    near, far = (-half_sizes - start) / direction, (half_sizes - start) / direction
    enter = torch.minimum(near, far).amax(-1)
    leave = torch.maximum(near, far).amin(-1)
    return (enter <= leave) & (leave >= 0.0) & (enter <= 1.0)


def ray_cast_hidden(model: mujoco.MjModel, data: mujoco.MjData, object_body: int, eyes: np.ndarray, points: np.ndarray,
                    margin: float = 0.0) -> np.ndarray:
    """The same question put to MuJoCo's ray cast, one ray at a time (too slow for a step; what
    `hidden` is checked against): which points [M,3] have an arm geom in front of them from each
    eye [C,3] [M,C], `margin` (m) short of the point. The object's body, the static geoms (the
    table) and the groups a camera does not show are left out (`mj_ray` skips transparent ones)."""
    out = np.zeros((len(points), len(eyes)), dtype=bool)
    geom = np.zeros(1, dtype=np.int32)
    groups = (np.arange(mujoco.mjNGROUP) < SEEN_GROUPS).astype(np.uint8)
    for c, eye in enumerate(np.asarray(eyes, dtype=float)):
        for m, point in enumerate(np.asarray(points, dtype=float)):
            ray = point - eye
            x = mujoco.mj_ray(model, data, eye, ray, groups, 0, object_body, geom)
            out[m, c] = 0 <= x < 1 - margin / np.linalg.norm(ray)
    return out
