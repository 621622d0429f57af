"""The student's partial clouds for N environments at once, from visibility tables.

`partial_cloud` (observations.py) ray-casts each camera's 19,200 rays at the mesh: about 11 ms
an object, too slow for 64 environments at 10 Hz. What a camera sees of a rigid object, apart
from the arm, depends on the direction it looks at the object from, in the object's frame: the
cameras are 0.75 m away and the objects at most 0.3 m across, so the direction from the eye
to the object's centre stands for all of its rays (within ±11°). So each object carries a dense
area-uniform sample of its surface with normals and, computed once, a table of which samples
are seen from each of `DIRECTIONS` view directions (an orthographic z-buffer per direction:
samples facing the view and within `DEPTH_TOLERANCE` of their pixel's nearest). A step then only
looks up each camera's nearest direction, takes a random subset of the samples as candidates,
keeps the seen ones inside the camera's image and the workspace (point by point only for an
object near an edge of either), moves each along its ray by the depth noise and draws 512, as
`partial_cloud` does. The clouds agree with the ray cast to
about a pixel's footprint (BENCHMARKS.md, issue 19). The arm moves, so what it hides is tested
at each step instead (`occlusion`), where a caller passes its pose.
"""

from __future__ import annotations

import itertools

import numpy as np
import torch
import trimesh

from gomp.envs.observations import CAMERAS, DEPTH_NOISE, WORKSPACE, Camera
from gomp.envs.occlusion import ArmPose, hidden
from gomp_data.shards import OBSERVATION_POINTS

SAMPLES = 4096
"""Surface samples per object: a few per pixel footprint (5 mm) on the largest primitives, so
that the front surface leaves no holes for the back to show through."""
DIRECTIONS = 3
"""Subdivisions of the icosphere whose 642 vertices are the tabled view directions (about 8°
apart: the nearest is within 4° of any)."""
PIXEL = 0.005
"""The tables' pixel (m): the cameras' footprint at 0.75 m (2 tan 21° / 120 of it)."""
DEPTH_TOLERANCE = 0.005
"""Samples within this depth (m) of their pixel's nearest count as seen: over a pixel's
footprint a surface seen obliquely spans about that much."""
CANDIDATES = 1024
"""Samples tried per camera and step: about a third of them are seen by a camera, so three
cameras' candidates give about 1,100 seen points to draw the 512 from (7.9 ms for 64
environments, 10.5 ms at 1,536: BENCHMARKS.md, issue 19)."""


def surface_sample(mesh: trimesh.Trimesh, count: int = SAMPLES, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """An area-uniform sample of the mesh's surface and its outward face normals, object frame."""
    points, faces = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(points), np.asarray(mesh.face_normals[faces])


def view_directions(subdivisions: int = DIRECTIONS) -> torch.Tensor:
    """Unit view directions spread evenly over the sphere [K,3]."""
    return torch.tensor(trimesh.creation.icosphere(subdivisions).vertices, dtype=torch.float32)


def visibility(points: torch.Tensor, normals: torch.Tensor, directions: torch.Tensor, pixel: float = PIXEL,
               tolerance: float = DEPTH_TOLERANCE, chunk: int = 64) -> torch.Tensor:
    """Which samples [P,3] (normals [P,3]) a camera looking along each direction [K,3] sees,
    self-occlusion included [K,P] bool: an orthographic z-buffer per direction."""
    points = points - points.mean(0)
    radius = float(points.norm(dim=1).max())
    cells = 2 * int(np.ceil(radius / pixel)) + 1
    seen = []
    for d in directions.split(chunk):
        helper = torch.where((d[:, 2:].abs() < 0.9), torch.tensor([0.0, 0.0, 1.0]), torch.tensor([1.0, 0.0, 0.0]))
        e1 = torch.nn.functional.normalize(torch.cross(d, helper, dim=1), dim=1)
        e2 = torch.cross(d, e1, dim=1)
        u = (points @ e1.T / pixel).round().long() + cells // 2  # [P,k]
        v = (points @ e2.T / pixel).round().long() + cells // 2
        depth = points @ d.T
        facing = normals @ d.T < 0
        flat = torch.arange(len(d)) * cells * cells + v * cells + u
        flat = torch.where(facing, flat, len(d) * cells * cells)
        nearest = torch.full((len(d) * cells * cells + 1,), torch.inf).scatter_reduce_(0, flat.reshape(-1), depth.reshape(-1), "amin")
        seen.append((facing & (depth <= nearest[flat] + tolerance)).T)
    return torch.cat(seen)


class _Cameras:
    """The cameras as tensors: eyes, one map from world points to every camera's (forward,
    right, up) coordinates, and the image's half extents (tangents)."""

    def __init__(self, cameras: tuple[Camera, ...]) -> None:
        first = cameras[0]
        if any((c.width, c.height, c.fov_y_deg) != (first.width, first.height, first.fov_y_deg) for c in cameras):
            raise ValueError("the cameras must share one image size and field of view")
        self.eyes = torch.tensor(np.array([c.position for c in cameras]), dtype=torch.float32)  # [C,3]
        self.axes = torch.tensor(np.array([c.axes() for c in cameras]), dtype=torch.float32)  # [C,3,3]: forward, right, up
        self.matrix = self.axes.reshape(-1, 3).T.contiguous()  # [3,3C]: world → each camera's axes
        self.shift = torch.einsum("ck,kca->ca", self.eyes, self.matrix.view(3, len(cameras), 3)).reshape(-1)
        self.half_w, self.half_h = first.half_extents()

    def sees_whole(self, centre: torch.Tensor, radius: torch.Tensor) -> torch.Tensor:
        """Whether each camera's image holds the whole sphere (centre [N,3], radius [N]) [N,C]:
        then its points need no test of their own."""
        local = (centre[:, None] @ self.matrix - self.shift).view(len(centre), len(self.eyes), 3)
        ahead = local[..., 0] - radius[:, None]
        margin = radius[:, None] / ahead.clamp_min(1e-6)
        return ((ahead > 0) & (local[..., 1].abs() / ahead.clamp_min(1e-6) + margin <= self.half_w)
                & (local[..., 2].abs() / ahead.clamp_min(1e-6) + margin <= self.half_h))

    def in_image(self, world: torch.Tensor) -> torch.Tensor:
        """Whether points [N,M,3] are in each camera's image [N,M,C]."""
        local = (world @ self.matrix - self.shift).view(*world.shape[:2], len(self.eyes), 3)  # forward, right, up
        ahead = local[..., 0].clamp_min(1e-6)
        return ((local[..., 0] > 0) & ((local[..., 1] / ahead).abs() <= self.half_w)
                & ((local[..., 2] / ahead).abs() <= self.half_h))


class PartialClouds:
    """Partial clouds of N environments' objects: `set_objects` gives environments their
    object's surface sample (its visibility table is computed once per distinct sample), a call
    the poses, and the arm's where it should hide what is behind it. Torch on the CPU, float32."""

    def __init__(self, num_envs: int, cameras: tuple[Camera, ...] = CAMERAS, count: int = OBSERVATION_POINTS,
                 depth_noise: float = DEPTH_NOISE, candidates: int = CANDIDATES, seed: int = 0) -> None:
        self.count, self.depth_noise, self.candidates = count, depth_noise, candidates
        self.cameras = _Cameras(cameras)
        self.directions = view_directions()
        self.generator = torch.Generator().manual_seed(seed)
        self.low, self.high = (torch.tensor(bound, dtype=torch.float32) for bound in WORKSPACE)
        self.keys: list[bytes] = []
        """The distinct surface samples (their bytes), in the order of the tables below."""
        self.points = self.centroids = self.radii = self.corners = self.seen = None
        """Per distinct sample: points [O,P,3], centroid [O,3], radius about it [O], the corners of
        its bounding box [O,8,3], visibility [O,K,P]."""
        self.object = torch.zeros(num_envs, dtype=torch.long)
        """Each environment's sample (an index into the tables)."""

    def set_objects(self, points: np.ndarray, normals: np.ndarray, env_ids) -> None:
        """Environments `env_ids` show the object of this surface sample [P,3] with normals
        [P,3] (object frame; one P for every object)."""
        key = np.ascontiguousarray(points, dtype=np.float32).tobytes()
        if key not in self.keys:
            p, n = torch.as_tensor(points, dtype=torch.float32), torch.as_tensor(normals, dtype=torch.float32)
            low, high = p.amin(0), p.amax(0)
            corners = torch.where(torch.tensor(list(itertools.product((False, True), repeat=3))), high, low)
            table = (p[None], p.mean(0)[None], (p - p.mean(0)).norm(dim=1).max()[None], corners[None],
                     visibility(p, n, self.directions)[None])
            self.points, self.centroids, self.radii, self.corners, self.seen = (
                table if self.points is None else
                (torch.cat([old, new]) for old, new in zip((self.points, self.centroids, self.radii, self.corners, self.seen), table)))
            self.keys.append(key)
        self.object[torch.as_tensor(env_ids)] = self.keys.index(key)

    def __call__(self, T_world_obj: np.ndarray | torch.Tensor, arm: ArmPose | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The clouds [N,count,3] (world frame) at poses [N,4,4], and how many candidate points
        each environment's cameras saw [N] (0: an empty view, its cloud zeros); with the arm's
        pose, less the points it hides from each camera."""
        T = torch.as_tensor(T_world_obj, dtype=torch.float32)
        R, t = T[:, :3, :3], T[:, :3, 3]
        centre = torch.einsum("nij,nj->ni", R, self.centroids[self.object]) + t
        looking = torch.nn.functional.normalize(centre[:, None] - self.cameras.eyes, dim=-1)  # [N,C,3], world
        nearest = (looking @ R @ self.directions.T).argmax(-1)  # [N,C]: the tabled direction, object frame
        tried = torch.randperm(self.points.shape[1], generator=self.generator)[:self.candidates]
        local = self.points.index_select(1, tried)[self.object]  # [N,M,3], object frame
        seen = self.seen[self.object[:, None], nearest].index_select(2, tried).transpose(1, 2)  # [N,M,C]
        radius = self.radii[self.object]
        whole = self.cameras.sees_whole(centre, radius)
        boxed = ((centre - radius[:, None] >= self.low) & (centre + radius[:, None] <= self.high))[:, :2].all(-1)
        z = torch.einsum("nmk,nk->nm", local, R[:, 2]) + t[:, 2:3]
        seen &= ((z >= self.low[2]) & (z <= self.high[2]))[..., None]  # the table's crop, on the height alone
        edge = torch.nonzero(~(whole.all(1) & boxed)).view(-1)
        if len(edge):  # objects near an image's edge or the workspace's: their points one by one
            world = torch.baddbmm(t[edge, None], local[edge], R[edge].transpose(1, 2))
            seen[edge] &= ((self.cameras.in_image(world) | whole[edge, None])
                           & ((world >= self.low) & (world <= self.high)).all(-1, keepdim=True))
        if arm is not None:  # every environment's points, against the geoms that can hide them
            world = torch.baddbmm(t[:, None], local, R.transpose(1, 2))
            corners = torch.baddbmm(t[:, None], self.corners[self.object], R.transpose(1, 2))
            seen &= ~hidden(self.cameras.eyes, self.cameras.axes, world, corners, arm, seen)
        return self._draw(local, R, t, seen)

    def _draw(self, local: torch.Tensor, R: torch.Tensor, t: torch.Tensor, seen: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """`count` of each environment's seen (candidate, camera) pairs: the first ones, the
        candidates being a random subset in random order, then repeats when fewer were seen (as
        `observations.resample`), moved to the world (pose R, t) and along their camera's ray by
        the depth noise."""
        n, m, c = seen.shape
        seen = seen.reshape(n, m * c)
        rank = seen.cumsum(1) - 1
        take = seen & (rank < self.count)
        chosen = torch.zeros(n, self.count + 1, dtype=torch.long)
        chosen.scatter_(1, torch.where(take, rank, self.count), torch.arange(m * c).expand(n, -1))
        visible = seen.sum(1)
        chosen = chosen[:, :self.count].gather(1, torch.arange(self.count)[None] % visible.clamp_min(1)[:, None])
        points = torch.baddbmm(t[:, None], local.gather(1, (chosen // c)[..., None].expand(-1, -1, 3)), R.transpose(1, 2))
        ray = torch.nn.functional.normalize(points - self.cameras.eyes[chosen % c], dim=-1)
        noise = torch.randn(chosen.shape, generator=self.generator)[..., None] * self.depth_noise
        return (points + ray * noise).masked_fill((visible == 0)[:, None, None], 0.0), visible
