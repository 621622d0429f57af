"""At a stop, the predicted grasp refined by the SE(3)-diffusion sampler on the observed partial
cloud (issue 19, item 5; beyond the paper, which executes the predicted grasp as it is).

The field and student heads regress one grasp, and miss by 2–7 cm where an object offers several
(BENCHMARKS.md, issue 7: the predicted grasp passes the re-grasp 0–53% of the time at perturbed
references, the taught one 77–100%). The sampler knows grasps, not which one the policy meant:
here it starts from the predicted grasp noised by about 2 cm and runs its reverse diffusion
from there down (`sample.refine_grasps`), so the draws stay near the prediction and
land on the sampler's grasp manifold. The draws and the prediction itself are turned to approach
straight down (what the top-down execution does to any grasp), those whose open hand holds a
cloud point or whose fingertips would go below the table's clearance are dropped, and the one of
lowest energy is kept; with none clear the prediction is kept. The cloud has no normals and the
sampler reads oriented points, so each point's normal is fitted to its neighbours and turned to
face a camera (a seen surface faces the camera that saw it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gomp.envs.observations import CAMERAS, Camera
from gomp_data.sampler import DEFAULT, encoded, energies, hand_holds_points, load, refine_grasps
from gomp_data.sim import CLEARANCE, lowest_gripper_point, nearest_top_down

NEIGHBOURS = 8
"""Points a normal is fitted to: about a 1 cm patch of a 512-point cloud of a cup; larger patches
round a small box's edges off further (k = 16, 32: 79%, 71% of its points within 25°, 8: 85%)."""
PIXEL = 0.01
"""The z-buffer's pixel (m at the cloud's distance) that decides which cameras see a point."""


@dataclass(frozen=True)
class RefineConfig:
    sampler: str = DEFAULT
    """The sampler checkpoint: a shipped name or a file."""
    draws: int = 32
    sigma: float = 0.15
    """The noise level the draws start from, in the sampler's normalised units (8 a metre): 1.9 cm
    and 0.15 rad. At 0.4 (5 cm, about the heads' position error) boxes gained as much, but round
    fruit lost: the clear draws far from the prediction were shallow grasps of the top
    (BENCHMARKS.md, issue 19, "The grasp at a stop, refined by the sampler")."""
    seed: int = 0


def oriented_normals(points: np.ndarray, cameras: tuple[Camera, ...] = CAMERAS, k: int = NEIGHBOURS) -> np.ndarray:
    """(N, 3) unit normals of a fused partial cloud (N, 3), world frame: the least-variance axis of
    each point's k nearest neighbours, its sign turned towards the cameras that see the point
    (`seen_by`). Towards the cloud's centre would turn a cup's inside wall the wrong way, and
    towards the camera faced most squarely a side face seen at a slant from one camera and
    squarely from behind by another (a box's sides: 4 in 10 wrong)."""
    points = np.asarray(points, dtype=np.float64)
    squared = np.square(points[:, None] - points[None]).sum(-1)
    near = np.argpartition(squared, min(k, len(points) - 1), axis=1)[:, :k]
    patches = points[near] - points[near].mean(axis=1, keepdims=True)
    normals = np.linalg.svd(patches)[2][:, 2]
    eyes = np.array([c.position for c in cameras], dtype=np.float64)
    views = eyes[None] - points[:, None]
    facing = np.einsum("nj,nkj->nk", normals, views / np.linalg.norm(views, axis=-1, keepdims=True))
    normals[(facing * seen_by(points, cameras)).sum(1) < 0] *= -1
    return normals


def seen_by(points: np.ndarray, cameras: tuple[Camera, ...] = CAMERAS, pixel: float = PIXEL) -> np.ndarray:
    """(N, C) whether each camera sees each point: the point is within `pixel` of the nearest
    point of the cloud in its `pixel`-wide bin of that camera's image (a z-buffer of the cloud)."""
    seen = np.zeros((len(points), len(cameras)), dtype=bool)
    for j, camera in enumerate(cameras):
        forward, right, up = camera.axes()
        rays = points - np.asarray(camera.position, dtype=np.float64)
        depth = rays @ forward
        size = pixel / np.median(depth)  # a pixel's angle: `pixel` wide at the cloud's distance
        bins = np.floor(np.stack([rays @ right, rays @ up], axis=1) / depth[:, None] / size).astype(np.int64)
        _, cell = np.unique(bins, axis=0, return_inverse=True)
        nearest = np.full(cell.max() + 1, np.inf)
        np.minimum.at(nearest, cell, depth)
        seen[:, j] = depth <= nearest[cell] + pixel
    return seen


class GraspRefiner:
    """Refines one predicted grasp at a time on its partial cloud (see the module docstring);
    `clearance`: the lowest fingertip height (m) a kept grasp may reach, the build's re-grasp's."""

    def __init__(self, config: RefineConfig = RefineConfig(), clearance: float = CLEARANCE) -> None:
        self.config, self.clearance = config, clearance
        self.net, _ = load(config.sampler)

    def __call__(self, cloud: np.ndarray, grasp: np.ndarray) -> np.ndarray:
        """The grasp (4, 4, world) to execute for a predicted grasp (4, 4) on a partial cloud (N, 3)."""
        c = self.config
        cloud = np.asarray(cloud, dtype=np.float64)
        shape, centre = encoded(self.net, np.concatenate([cloud, oriented_normals(cloud)], axis=1), c.seed)
        drawn = refine_grasps(self.net, shape, centre, np.asarray(grasp, dtype=np.float64), c.draws, c.sigma, c.seed)
        candidates = nearest_top_down(np.concatenate([np.asarray(grasp, dtype=np.float64)[None], drawn]))
        clear = ~hand_holds_points(candidates, cloud) & (lowest_gripper_point(candidates) >= self.clearance)
        if not clear.any():
            return candidates[0]
        energy = np.where(clear, energies(self.net, shape, centre, candidates), math.inf)
        return candidates[int(np.argmin(energy))]
