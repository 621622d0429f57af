"""The student's partial clouds for N environments at once, by z-buffering dense surface samples.

`partial_cloud` (observations.py) ray-casts each camera's 19,200 rays at the mesh: about 11 ms
an object, too slow for 64 environments at 10 Hz. Here each object carries a dense area-uniform
sample of its surface with normals, fixed at the start. A step moves every sample to its
environment's pose, keeps those facing each camera, projects them into its pixels and keeps, per
pixel, those within `DEPTH_TOLERANCE` of the nearest (the z-buffer, one `scatter_reduce` for all
environments and cameras); then depth noise along the ray, the workspace crop and 512 points
drawn per environment, as `partial_cloud` does. What a pixel sees is then a sample point, not
the exact ray hit: the clouds agree with the ray cast to about a pixel's footprint (BENCHMARKS.md,
issue 19). The arm does not occlude here (see `PartialClouds`).
"""

from __future__ import annotations

import numpy as np
import torch
import trimesh

from gomp.envs.observations import CAMERAS, DEPTH_NOISE, WORKSPACE, Camera
from gomp_data.shards import OBSERVATION_POINTS

SAMPLES = 4096
"""Surface samples per object: a few per z-buffer pixel's footprint (about 1 cm at 0.75 m) on a
box of the size of the largest primitives, so that the front surface leaves no holes for the
back to show through."""
DOWNSAMPLE = 2
"""The z-buffer has every second row and column of the cameras' pixels (80 × 60)."""
DEPTH_TOLERANCE = 0.005
"""Samples within this distance (m, per unit of DOWNSAMPLE) of a pixel's nearest one count as
seen: a pixel's footprint, over which a surface seen obliquely spans that much depth."""


def surface_sample(mesh: trimesh.Trimesh, count: int = SAMPLES, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """An area-uniform sample of the mesh's surface and its outward face normals, object frame."""
    points, faces = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(points), np.asarray(mesh.face_normals[faces])


class _Projection:
    """The cameras as one linear map: world points to each camera's (forward, right, up)
    coordinates, and the pixel grid (every `downsample`-th of the cameras' pixels)."""

    def __init__(self, cameras: tuple[Camera, ...], downsample: int) -> None:
        first = cameras[0]
        if any((c.width, c.height, c.fov_y_deg) != (first.width, first.height, first.fov_y_deg) for c in cameras):
            raise ValueError("the cameras must share one image size and field of view")
        eyes, axes = [], []
        for camera in cameras:
            eye, target = np.asarray(camera.position, float), np.asarray(camera.target, float)
            forward = (target - eye) / np.linalg.norm(target - eye)
            right = np.cross(forward, [0.0, 0.0, 1.0])
            right /= np.linalg.norm(right)
            eyes.append(eye)
            axes.append(np.stack([forward, right, np.cross(right, forward)]))
        self.eyes = torch.tensor(np.stack(eyes), dtype=torch.float32)  # [C,3]
        matrix = torch.tensor(np.concatenate(axes), dtype=torch.float32).T  # [3, 3C]: world → every camera's axes
        self.matrix, self.shift = matrix, (self.eyes[:, None, :] @ matrix.view(3, -1, 3).permute(1, 0, 2)).reshape(-1)
        self.cameras = len(cameras)
        self.width, self.height = first.width // downsample, first.height // downsample
        half_h = float(np.tan(np.radians(first.fov_y_deg) / 2))
        self.scale = ((self.width - 1) / (2 * half_h * first.width / first.height), (self.height - 1) / (2 * half_h))

    def pixels(self, world: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """World points [N,P,3] → for each camera [N,P,C]: the pixel index within that
        camera's image (−1 outside it) and the distance from the eye."""
        local = (world @ self.matrix - self.shift).view(*world.shape[:2], self.cameras, 3)  # forward, right, up
        depth = local[..., 0].clamp_min(1e-6)
        u = (local[..., 1] / depth * self.scale[0] + (self.width - 1) / 2).round_()
        v = (local[..., 2] / depth * self.scale[1] + (self.height - 1) / 2).round_()
        inside = (local[..., 0] > 0) & (u >= 0) & (u < self.width) & (v >= 0) & (v < self.height)
        return torch.where(inside, v * self.width + u, -1.0).long(), local.norm(dim=-1)


class PartialClouds:
    """Partial clouds of N environments' objects, each environment given its object's surface
    sample (`set_objects`) and, every step, its pose. Torch on the CPU, float32.

    The arm's occlusion is left out: sampling its links densely enough to occlude (about 0.5 m²
    of surface) would cost several times the object's samples; the paper's student sees the arm
    in its cameras, ours sees the object unobstructed."""

    def __init__(self, num_envs: int, cameras: tuple[Camera, ...] = CAMERAS, count: int = OBSERVATION_POINTS,
                 depth_noise: float = DEPTH_NOISE, tolerance: float = DEPTH_TOLERANCE, downsample: int = DOWNSAMPLE,
                 seed: int = 0) -> None:
        self.num_envs, self.count, self.depth_noise, self.tolerance = num_envs, count, depth_noise, tolerance * downsample
        self.projection = _Projection(cameras, downsample)
        self.points = torch.zeros(num_envs, 1, 3)
        self.normals = torch.zeros(num_envs, 1, 3)
        self.generator = torch.Generator().manual_seed(seed)
        self.low, self.high = (torch.tensor(bound, dtype=torch.float32) for bound in WORKSPACE)
        pixels = self.projection.width * self.projection.height
        self.offsets = (torch.arange(num_envs)[:, None, None] * cameras.__len__() + torch.arange(len(cameras))) * pixels
        self.nearest = torch.empty(num_envs * len(cameras) * pixels + 1)
        """The z-buffer of every environment's cameras, flat, and one slot for what no pixel sees."""

    def set_objects(self, points: np.ndarray, normals: np.ndarray, env_ids: np.ndarray | None = None) -> None:
        """Surface samples [n,P,3] and normals [n,P,3] (object frame) of environments `env_ids`
        (all by default); every environment's sample has the same P."""
        ids = slice(None) if env_ids is None else torch.as_tensor(env_ids)
        points, normals = torch.as_tensor(points, dtype=torch.float32), torch.as_tensor(normals, dtype=torch.float32)
        if self.points.shape[1] != points.shape[1]:
            self.points = torch.zeros(self.num_envs, points.shape[1], 3)
            self.normals = torch.zeros(self.num_envs, points.shape[1], 3)
        self.points[ids], self.normals[ids] = points, normals

    def __call__(self, T_world_obj: np.ndarray | torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The clouds [N,count,3] (world frame) at poses [N,4,4], and how many samples each
        environment's cameras saw inside the workspace [N] (0: an empty view, its cloud zeros)."""
        T = torch.as_tensor(T_world_obj, dtype=torch.float32)
        R, t = T[:, :3, :3].transpose(1, 2), T[:, None, :3, 3]
        world = torch.baddbmm(t, self.points, R)  # [N,P,3]
        normals = torch.bmm(self.normals, R)
        index, distance = self.projection.pixels(world)  # [N,P,C]
        facing = (normals * world).sum(-1, keepdim=True) < normals @ self.projection.eyes.T  # n·(p − eye) < 0
        inside = ((world >= self.low) & (world <= self.high)).all(-1, keepdim=True)
        flat = torch.where((index >= 0) & facing & inside, index + self.offsets, len(self.nearest) - 1)
        self.nearest.fill_(torch.inf).scatter_reduce_(0, flat.view(-1), distance.view(-1), "amin")
        seen = (flat < len(self.nearest) - 1) & (distance <= self.nearest[flat] + self.tolerance)
        return self._draw(world, distance, seen)

    def _draw(self, world: torch.Tensor, distance: torch.Tensor, seen: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """`count` of each environment's seen (sample, camera) pairs, distinct while there are
        enough, then repeats (as `observations.resample`), each moved along its camera's ray by
        the depth noise."""
        n, p, c = seen.shape
        seen = seen.view(n, p * c)
        keys = torch.rand(seen.shape, generator=self.generator) + seen.float()  # seen pairs first, in random order
        chosen = keys.topk(self.count, dim=1).indices
        visible = seen.sum(1)
        chosen = chosen.gather(1, torch.arange(self.count)[None] % visible.clamp_min(1)[:, None])
        points = world.gather(1, (chosen // c)[..., None].expand(-1, -1, 3))
        ray = points - self.projection.eyes[chosen % c]
        noise = torch.randn(chosen.shape, generator=self.generator) * self.depth_noise
        clouds = points + ray * (noise / distance.view(n, p * c).gather(1, chosen))[..., None]
        return clouds.masked_fill((visible == 0)[:, None, None], 0.0), visible
