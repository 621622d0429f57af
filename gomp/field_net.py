"""The network that reads a partial point cloud and predicts graspability (paper §4.3, appendix).

A PointNet (shared per-point MLP, max pool) over the 512 points centred on their centroid, and
one head, which also reads the centroid's offset from the workspace centre, for d̄ and the grasp
of the nearest reference (position relative to the centroid and the 6D rotation, Zhou et al.
2019). Centring makes the shape features the same wherever the object lies; with world-frame
points the grasp position was 20–40 mm off on held-out objects near their references. The paper's losses: Huber on d̄ (weight 100), MSE on the grasp
position (100) and on the 6D rotation (10). The Panda hand is symmetric under a half turn about
its approach axis, so grasps are canonicalised before the loss: the turn whose closing axis
points to +y in the world.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from gomp.observations import WORKSPACE_CENTRE

W_DISTANCE, W_POSITION, W_ROTATION = 100.0, 100.0, 10.0


@dataclass(frozen=True)
class FieldNetConfig:
    widths: tuple[int, ...] = (64, 128, 256)
    head: int = 128

    def to_dict(self) -> dict:
        return asdict(self)


class FieldNet(nn.Module):
    def __init__(self, config: FieldNetConfig = FieldNetConfig()) -> None:
        super().__init__()
        self.config = config
        layers, width = [], 3
        for out in config.widths:
            layers += [nn.Linear(width, out), nn.LayerNorm(out), nn.ReLU()]
            width = out
        self.points = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.Linear(width + 3, config.head), nn.ReLU(), nn.Linear(config.head, 10))

    def forward(self, clouds: torch.Tensor) -> dict[str, torch.Tensor]:
        """clouds [B, N, 3] world frame → d̄ [B], grasp position [B, 3] (world), 6D rotation [B, 6]."""
        centroid = clouds.mean(1)
        features = self.points(clouds - centroid[:, None]).max(1).values
        offset = centroid - torch.as_tensor(WORKSPACE_CENTRE, dtype=clouds.dtype, device=clouds.device)
        out = self.head(torch.cat([features, offset], 1))
        return {"dbar": out[:, 0], "position": out[:, 1:4] + centroid, "rotation6d": out[:, 4:]}


def canonical_grasps(T_world_grasp: np.ndarray) -> np.ndarray:
    """The half turn about the approach axis that makes the closing axis (x) point to +y (to +x
    when it is level with the world x axis)."""
    T = np.array(T_world_grasp, dtype=np.float64)
    x = T[:, :3, 0]
    flip = (x[:, 1] < 0) | ((x[:, 1] == 0) & (x[:, 0] < 0))
    T[flip, :3, :2] *= -1
    return T


def targets(dbar: np.ndarray, T_world_grasp: np.ndarray) -> dict[str, torch.Tensor]:
    """Training targets from field labels: d̄, grasp position, 6D rotation (first two columns)."""
    T = canonical_grasps(T_world_grasp)
    return {"dbar": torch.as_tensor(dbar, dtype=torch.float32),
            "position": torch.as_tensor(T[:, :3, 3], dtype=torch.float32),
            "rotation6d": torch.as_tensor(T[:, :3, :2].transpose(0, 2, 1).reshape(-1, 6), dtype=torch.float32)}


def grasp_poses(prediction: dict[str, torch.Tensor]) -> np.ndarray:
    """(B, 4, 4) float64 world grasps from predicted positions and 6D rotations: Gram–Schmidt on
    the two predicted columns (closing axis x, then y), z = x × y."""
    r = prediction["rotation6d"].detach().double().cpu().numpy().reshape(-1, 2, 3)
    x = r[:, 0] / np.linalg.norm(r[:, 0], axis=1, keepdims=True)
    y = r[:, 1] - np.einsum("ni,ni->n", x, r[:, 1])[:, None] * x
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    T = np.tile(np.eye(4), (len(r), 1, 1))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, y, np.cross(x, y)
    T[:, :3, 3] = prediction["position"].detach().double().cpu().numpy()
    return T


def loss(prediction: dict[str, torch.Tensor], target: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
    """The paper's weighted sum, and its parts for logging."""
    parts = {
        "distance": nn.functional.huber_loss(prediction["dbar"], target["dbar"]),
        "position": nn.functional.mse_loss(prediction["position"], target["position"]),
        "rotation": nn.functional.mse_loss(prediction["rotation6d"], target["rotation6d"]),
    }
    total = W_DISTANCE * parts["distance"] + W_POSITION * parts["position"] + W_ROTATION * parts["rotation"]
    return total, {k: float(v.detach()) for k, v in parts.items()}
