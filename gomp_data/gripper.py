"""The Franka Panda hand in the gripper frame of DESIGN.md, and batched FCL collision checks.

Frame: origin at the hand base (flange), +z approach, fingers close along ±x, y is finger
thickness. Dimensions are the public collision-mesh extents (ACRONYM / Contact-GraspNet).
Collision is checked against the object's convex hulls, the same solids the MuJoCo trial
simulates, so "collision-free" means the same geometry everywhere (a triangle BVH of the mesh
would also miss a palm wholly inside a thick object).
"""

from __future__ import annotations

from dataclasses import dataclass

import fcl
import numpy as np
import trimesh

MAX_OPENING = 0.08
"""Distance between the finger inner faces when fully open (m): the 0.08 m stroke."""
TCP_Z = 0.1034
"""Grasp centre (tool centre point) on the approach axis (m)."""
HAND_SIZE = (0.204, 0.063, 0.092)
HAND_Z = (-0.026, 0.066)
FINGER_SIZE = (0.0265, 0.021, 0.0537)
FINGER_Z = (0.0585, 0.1122)
MASS = 0.73
"""kg, the Franka hand."""
GRIP_FORCE = 70.0
"""N, the hand's continuous grip force."""

CONTROL_POINTS = np.array(
    [
        [0.0, 0.0, 0.0],
        [0.05269, 0.0, 0.059],
        [-0.05269, 0.0, 0.059],
        [0.05269, 0.0, 0.10527],
        [-0.05269, 0.0, 0.10527],
    ]
)
"""Base, then each finger at mid-pad height and at the tip (Contact-GraspNet's points)."""


@dataclass(frozen=True)
class Box:
    size: tuple[float, float, float]
    centre: tuple[float, float, float]


def collision_boxes(opening: float = MAX_OPENING) -> list[Box]:
    """Palm and the two fingers, with the fingers' inner faces at x = ±opening/2."""
    if not 0.0 <= opening <= MAX_OPENING:
        raise ValueError(f"opening {opening} outside [0, {MAX_OPENING}]")
    finger_x = opening / 2 + FINGER_SIZE[0] / 2
    finger_z = sum(FINGER_Z) / 2
    return [
        Box(HAND_SIZE, (0.0, 0.0, sum(HAND_Z) / 2)),
        Box(FINGER_SIZE, (finger_x, 0.0, finger_z)),
        Box(FINGER_SIZE, (-finger_x, 0.0, finger_z)),
    ]


def gripper_mesh(opening: float = MAX_OPENING) -> trimesh.Trimesh:
    """The collision boxes as one mesh in the gripper frame, for pictures and checks."""
    parts = [trimesh.creation.box(b.size, trimesh.transformations.translation_matrix(b.centre)) for b in collision_boxes(opening)]
    return trimesh.util.concatenate(parts)


def _fcl_convex(hull: trimesh.Trimesh) -> fcl.CollisionObject:
    faces = np.hstack([np.full((len(hull.faces), 1), 3), hull.faces]).ravel()
    return fcl.CollisionObject(fcl.Convex(np.asarray(hull.vertices, dtype=np.float64), len(hull.faces), faces), fcl.Transform())


class GripperCollider:
    """Gripper-versus-object collision, FCL objects built once per object and reused.

    Each query only moves the three gripper boxes with `setTransform`; the object's hulls
    stay registered in one broad-phase tree, so no BVH or hull is rebuilt per query.
    """

    def __init__(self, hulls: list[trimesh.Trimesh], table_z: float | None = None) -> None:
        self._objects = [_fcl_convex(h) for h in hulls]
        if table_z is not None:
            self._objects.append(fcl.CollisionObject(fcl.Halfspace(np.array([0.0, 0.0, 1.0]), table_z), fcl.Transform()))
        self._scene = fcl.DynamicAABBTreeCollisionManager()
        self._scene.registerObjects(self._objects)
        self._scene.setup()
        self._box_shapes: dict[float, list[tuple[fcl.CollisionObject, np.ndarray]]] = {}

    def _boxes(self, opening: float) -> list[tuple[fcl.CollisionObject, np.ndarray]]:
        key = round(float(opening), 9)
        if key not in self._box_shapes:
            self._box_shapes[key] = [(fcl.CollisionObject(fcl.Box(*b.size), fcl.Transform()), np.asarray(b.centre)) for b in collision_boxes(opening)]
        return self._box_shapes[key]

    def in_collision(self, T_obj_grasp: np.ndarray, opening: float = MAX_OPENING) -> np.ndarray:
        """bool[N]: does the gripper at each pose (N, 4, 4) touch the object (or the table)?"""
        poses = np.asarray(T_obj_grasp, dtype=np.float64).reshape(-1, 4, 4)
        boxes = self._boxes(opening)
        hit = np.zeros(len(poses), dtype=bool)
        request = fcl.CollisionRequest()
        for i, T in enumerate(poses):
            R, t = T[:3, :3], T[:3, 3]
            for box, centre in boxes:
                box.setTransform(fcl.Transform(R, R @ centre + t))
                if self._collides(box, request):
                    hit[i] = True
                    break
        return hit

    def _collides(self, box: fcl.CollisionObject, request: fcl.CollisionRequest) -> bool:
        data = fcl.CollisionData(request=request)
        self._scene.collide(box, data, fcl.defaultCollisionCallback)
        return bool(data.result.is_collision)
