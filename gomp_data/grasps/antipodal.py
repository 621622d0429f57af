"""Antipodal grasp candidates for the Panda hand (ACRONYM's sampler, with a friction-cone test).

A surface point and its inward normal give a closing direction, tilted at random inside the
friction cone; a ray along it finds the opposite contact. The pair is kept when the chord fits
the stroke and both contact normals lie inside the cone; the fingers are centred on the chord,
rolled at random about the closing axis and placed at one of a few depths along the approach.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from gomp_data.gripper import MAX_OPENING, TCP_Z, GripperCollider

DEPTHS = (-0.006, 0.0, 0.01, 0.02)
"""How far the contact sits below the TCP along the fingers (m), from 2.8 mm short of the
fingertips (needed to pick thin objects lying flat with the tips clear of the table) to mid-pad."""


@dataclass
class Candidates:
    T_obj_grasp: np.ndarray
    """(N, 4, 4) gripper poses in the object frame."""
    width: np.ndarray
    """(N,) chord length between the two contacts (m)."""
    contacts: np.ndarray
    """(N, 2, 3) the two contact points."""
    collision: np.ndarray
    """(N,) the gripper at full opening touches the object: rejected before any trial."""
    sampled: int
    """How many surface points were drawn to get these (for the acceptance rate)."""

    def collision_free(self) -> "Candidates":
        keep = ~self.collision
        return Candidates(self.T_obj_grasp[keep], self.width[keep], self.contacts[keep], self.collision[keep], self.sampled)


def _perpendicular(axis: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Unit vectors perpendicular to each row of `axis`, uniformly random about it."""
    v = rng.normal(size=axis.shape)
    v -= np.einsum("ij,ij->i", v, axis)[:, None] * axis
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _tilt(axis: np.ndarray, max_angle: float, rng: np.random.Generator) -> np.ndarray:
    """Each axis turned by a random angle in [0, max_angle) about a random perpendicular."""
    angle = rng.uniform(0.0, max_angle, size=len(axis))[:, None]
    return np.cos(angle) * axis + np.sin(angle) * _perpendicular(axis, rng)


def grasp_frames(centre: np.ndarray, closing: np.ndarray, approach: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """(N, 4, 4) gripper poses: x = closing axis, z = approach, TCP `depth` beyond the chord centre."""
    T = np.tile(np.eye(4), (len(centre), 1, 1))
    T[:, :3, 0] = closing
    T[:, :3, 1] = np.cross(approach, closing)
    T[:, :3, 2] = approach
    T[:, :3, 3] = centre - (TCP_Z - depth)[:, None] * approach
    return T


def sample_antipodal(
    mesh: trimesh.Trimesh,
    collider: GripperCollider,
    count: int,
    rng: np.random.Generator,
    friction: float = 0.5,
    min_width: float = 0.002,
    margin: float = 0.002,
    max_rounds: int = 20,
) -> Candidates:
    """Antipodal candidates until `count` of them are collision-free (fewer only when the object
    has few), with the colliding ones drawn on the way kept and flagged."""
    cone = np.arctan(friction)
    kept: list[tuple[np.ndarray, ...]] = []
    have, sampled = 0, 0
    for _ in range(max_rounds):
        if have >= count:
            break
        batch = max(256, 2 * (count - have))
        sampled += batch
        points, faces = trimesh.sample.sample_surface(mesh, batch, seed=int(rng.integers(2**31)))
        normals = mesh.face_normals[faces]
        closing = _tilt(-normals, cone, rng)
        hits, rays, tris = mesh.ray.intersects_location(points + 1e-5 * closing, closing, multiple_hits=False)
        if len(rays) == 0:
            continue
        p1, axis, p2, n2 = points[rays], closing[rays], hits, mesh.face_normals[tris]
        width = np.linalg.norm(p2 - p1, axis=1)
        inside_cone = np.einsum("ij,ij->i", axis, n2) >= np.cos(cone)  # finger 2 pushes along -axis
        ok = (width > min_width) & (width < MAX_OPENING - margin) & inside_cone
        if not ok.any():
            continue
        p1, p2, axis, width = p1[ok], p2[ok], axis[ok], width[ok]
        approach = _perpendicular(axis, rng)
        depth = rng.choice(np.asarray(DEPTHS), size=len(width))
        T = grasp_frames((p1 + p2) / 2, axis, approach, depth)
        collision = collider.in_collision(T, MAX_OPENING)
        kept.append((T, width, np.stack([p1, p2], axis=1), collision))
        have += int((~collision).sum())
    if not kept:
        return Candidates(np.zeros((0, 4, 4)), np.zeros(0), np.zeros((0, 2, 3)), np.zeros(0, dtype=bool), sampled)
    T, width, contacts, collision = (np.concatenate(x) for x in zip(*kept))
    end = int(np.searchsorted(np.cumsum(~collision), count) + 1) if have > count else len(T)
    return Candidates(T[:end], width[:end], contacts[:end], collision[:end], sampled)
