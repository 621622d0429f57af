"""The network that reads a partial point cloud and predicts graspability (paper §4.3, appendix).

A PointNet (shared per-point MLP, max pool) over the 512 points, each given both relative to the
cloud's centroid (the shape, the same wherever the object lies) and to the workspace centre
(where it lies, which d̄ depends on), and one head for d̄ and the grasp of the nearest reference:
its position relative to the centroid and its 6D rotation (Zhou et al. 2019). The paper's
losses: Huber on d̄ (weight 100), MSE on the grasp position (100) and on the 6D rotation (10).
The Panda hand is symmetric under a half turn about its approach axis, so the rotation's MSE is
taken to the nearer of the two equivalent grasps; a fixed canonical turn instead would make
nearly equal grasps either side of its cut opposite targets, which MSE averages to nothing.

One head regresses one grasp, so it averages the grasps of references the cloud cannot tell
apart: for a bowl, any point of its rim, and it predicts the bowl's centre (BENCHMARKS.md, issue
7, has this and the K-hypothesis head that was tried for it and did worse overall).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from gomp.envs.observations import WORKSPACE_CENTRE
from gomp_data.poses import from_rotation_6d, rotation_6d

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
        layers, width = [], 6
        for out in config.widths:
            layers += [nn.Linear(width, out), nn.LayerNorm(out), nn.ReLU()]
            width = out
        self.points = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.Linear(width, config.head), nn.ReLU(), nn.Linear(config.head, 10))

    def forward(self, clouds: torch.Tensor) -> dict[str, torch.Tensor]:
        """clouds [B, N, 3] world frame → d̄ [B], grasp position [B, 3] (world), 6D rotation [B, 6]."""
        centroid = clouds.mean(1, keepdim=True)
        centre = torch.as_tensor(WORKSPACE_CENTRE, dtype=clouds.dtype, device=clouds.device)
        features = self.points(torch.cat([clouds - centroid, clouds - centre], 2)).max(1).values
        out = self.head(features)
        return {"dbar": out[:, 0], "position": out[:, 1:4] + centroid[:, 0], "rotation6d": out[:, 4:]}


def targets(dbar: np.ndarray, T_world_grasp: np.ndarray) -> dict[str, torch.Tensor]:
    """Training targets from field labels: d̄, grasp position, 6D rotation (first two columns)."""
    T = np.asarray(T_world_grasp, dtype=np.float64)
    return {"dbar": torch.as_tensor(dbar, dtype=torch.float32),
            "position": torch.as_tensor(T[:, :3, 3], dtype=torch.float32),
            "rotation6d": torch.as_tensor(rotation_6d(T), dtype=torch.float32)}


def symmetric_rotation_mse(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """MSE of the 6D rotation to the nearer of the two equivalent grasps: a half turn about the
    approach axis negates both columns, so the target and its negation are the same grasp."""
    return torch.minimum(((predicted - target) ** 2).mean(1), ((predicted + target) ** 2).mean(1)).mean()


def grasp_poses(prediction: dict[str, torch.Tensor]) -> np.ndarray:
    """(B, 4, 4) float64 world grasps from predicted positions and 6D rotations (closing axis x,
    then y; `gomp_data.poses.from_rotation_6d`)."""
    numpy = {k: prediction[k].detach().double().cpu().numpy() for k in ("rotation6d", "position")}
    return from_rotation_6d(numpy["rotation6d"], numpy["position"])


def loss(prediction: dict[str, torch.Tensor], target: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
    """The paper's weighted sum, and its parts for logging."""
    parts = {
        "distance": nn.functional.huber_loss(prediction["dbar"], target["dbar"]),
        "position": nn.functional.mse_loss(prediction["position"], target["position"]),
        "rotation": symmetric_rotation_mse(prediction["rotation6d"], target["rotation6d"]),
    }
    total = W_DISTANCE * parts["distance"] + W_POSITION * parts["position"] + W_ROTATION * parts["rotation"]
    return total, {k: float(v.detach()) for k, v in parts.items()}
