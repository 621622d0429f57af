"""Object point clouds as the policies see them (paper §5.1 and appendix, "Observations").

The student sees a partial cloud: the object ray-cast (trimesh with embree) from three fixed
depth cameras around the table, with noise along each ray as a depth sensor has, fused, cropped
to the workspace box and resampled to 512 points. The teacher sees the full cloud: the shard's
512-point surface sample moved to the object's pose. The paper renders with nvdiffrast in
IsaacLab and gives no camera placement; ours is below, chosen to see the workspace from three
sides as its real setup's three RealSense cameras do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from gomp_data.shards import OBSERVATION_POINTS as POINTS
WORKSPACE_CENTRE = np.array([0.5, 0.0, 0.0])
"""The table point under the gripper's home position (DESIGN.md: home (0.5, 0, 0.4))."""
WORKSPACE = (np.array([0.2, -0.3, 0.002]), np.array([0.8, 0.3, 0.5]))
"""Crop box (m): the table area the robot works on, from 2 mm above the table top so that
contact noise does not count as object."""
DEPTH_NOISE = 0.002
"""σ of the noise along each ray (m): about a D435's at 0.6 m."""


@dataclass(frozen=True)
class Camera:
    position: tuple[float, float, float]
    target: tuple[float, float, float] = tuple(WORKSPACE_CENTRE)
    width: int = 160
    height: int = 120
    fov_y_deg: float = 42.0
    """Vertical field of view: a D435's depth stream is about 58° × 87°, cropped here to the table."""

    def axes(self) -> np.ndarray:
        """The camera's forward, right and up unit vectors (rows, world frame), z up."""
        eye, target = np.asarray(self.position, dtype=float), np.asarray(self.target, dtype=float)
        forward = (target - eye) / np.linalg.norm(target - eye)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        return np.stack([forward, right, np.cross(right, forward)])

    def half_extents(self) -> tuple[float, float]:
        """Tangents of the half field of view, horizontal and vertical."""
        half_h = float(np.tan(np.radians(self.fov_y_deg) / 2))
        return half_h * self.width / self.height, half_h

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Ray origins and unit directions, one per pixel (pinhole camera looking at the target)."""
        eye = np.asarray(self.position, dtype=float)
        forward, right, up = self.axes()
        half_w, half_h = self.half_extents()
        u = np.linspace(-half_w, half_w, self.width)
        v = np.linspace(-half_h, half_h, self.height)
        uu, vv = np.meshgrid(u, v)
        directions = forward + uu[..., None] * right + vv[..., None] * up
        directions = directions.reshape(-1, 3)
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        return np.broadcast_to(eye, directions.shape), directions


def _around_table(radius: float = 0.75, height: float = 0.55) -> tuple[Camera, ...]:
    """Three cameras 120° apart around the workspace centre, looking down at it."""
    angles = np.radians([0.0, 120.0, 240.0])
    return tuple(Camera((WORKSPACE_CENTRE[0] + radius * np.cos(a), WORKSPACE_CENTRE[1] + radius * np.sin(a), height))
                 for a in angles)


CAMERAS = _around_table()


def visible_points(mesh: trimesh.Trimesh, T_world_obj: np.ndarray, camera: Camera, rng: np.random.Generator,
                   depth_noise: float = DEPTH_NOISE) -> np.ndarray:
    """World points where the camera's rays first hit the object at `T_world_obj`, moved along
    the ray by Gaussian depth noise. The rays are moved into the object frame instead of the mesh
    into the world, so the mesh's ray-casting structure is built once and reused."""
    origins, directions = camera.rays()
    R, t = T_world_obj[:3, :3], T_world_obj[:3, 3]
    hits, rays, _ = mesh.ray.intersects_location((origins - t) @ R, directions @ R, multiple_hits=False)
    noise = rng.normal(0.0, depth_noise, len(hits))[:, None] if depth_noise > 0 else 0.0
    return hits @ R.T + t + directions[rays] * noise


def resample(points: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Exactly `count` points: a random subset, or all of them plus random repeats when fewer."""
    if len(points) >= count:
        return points[rng.choice(len(points), count, replace=False)]
    return np.concatenate([points, points[rng.choice(len(points), count - len(points))]])


def partial_cloud(mesh: trimesh.Trimesh, T_world_obj: np.ndarray, rng: np.random.Generator,
                  cameras: tuple[Camera, ...] = CAMERAS, count: int = POINTS, depth_noise: float = DEPTH_NOISE) -> np.ndarray:
    """The student's observation of `mesh` (object frame) at `T_world_obj`: [count, 3] float32,
    world frame. Raises ValueError when no camera sees the object inside the workspace."""
    T = np.asarray(T_world_obj, dtype=np.float64)
    fused = np.concatenate([visible_points(mesh, T, camera, rng, depth_noise) for camera in cameras])
    lo, hi = WORKSPACE
    inside = fused[np.all((fused >= lo) & (fused <= hi), axis=1)]
    if not len(inside):
        raise ValueError("no camera sees the object inside the workspace")
    return resample(inside, count, rng).astype(np.float32)


def full_cloud(observation_points: np.ndarray, T_world_obj: np.ndarray) -> np.ndarray:
    """The teacher's observation: the shard's object-frame surface sample at the pose, [N, 3] float32."""
    points = np.asarray(observation_points, dtype=np.float64)
    return (points @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]).astype(np.float32)
