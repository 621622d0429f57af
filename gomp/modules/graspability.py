"""The cloud encoder and the graspability heads, shared by the field network and the student
(paper §4.3 and §4.5, appendix "Policy Architecture", "Optimization").

`CloudEncoder` is a PointNet (shared per-point MLP, max pool) over a point cloud, each point
given both relative to the cloud's centroid (the shape, the same wherever the object lies) and
to the workspace centre (where it lies, which d̄ depends on). `GraspabilityHeads` reads a
feature vector and predicts d̄ and the grasp of the nearest reference: its position relative to
the cloud's centroid and its 6D rotation (Zhou et al. 2019). `graspability_loss` is the paper's:
Huber on d̄ (weight 100), MSE on the grasp position (100) and on the 6D rotation (10). The Panda
hand is symmetric under a half turn about its approach axis, so the rotation's MSE is taken to
the nearer of the two equivalent grasps; a fixed canonical turn instead would make nearly equal
grasps either side of its cut opposite targets, which MSE averages to nothing.

Both predict d̄ = d̃ / L, scale-free, which the stopping rule reads (the paper's student predicts
d̃ and divides by L).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from gomp.envs.observations import WORKSPACE_CENTRE
from gomp_data.poses import from_rotation_6d, rotation_6d

W_DISTANCE, W_POSITION, W_ROTATION = 100.0, 100.0, 10.0


class CloudEncoder(nn.Module):
    def __init__(self, widths: tuple[int, ...] = (64, 128, 256)) -> None:
        super().__init__()
        layers, width = [], 6
        for out in widths:
            layers += [nn.Linear(width, out), nn.LayerNorm(out), nn.ReLU()]
            width = out
        self.points = nn.Sequential(*layers)
        self.output_dim = width

    def forward(self, clouds: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """clouds [B, N, 3], world frame → features [B, output_dim] and the centroid [B, 3]."""
        centroid = clouds.mean(1, keepdim=True)
        centre = torch.as_tensor(WORKSPACE_CENTRE, dtype=clouds.dtype, device=clouds.device)
        features = self.points(torch.cat([clouds - centroid, clouds - centre], 2)).max(1).values
        return features, centroid[:, 0]


class GraspabilityHeads(nn.Module):
    def __init__(self, input_dim: int, hidden: int = 128) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(input_dim, hidden), nn.ReLU(), nn.Linear(hidden, 10))

    def forward(self, features: torch.Tensor, centroid: torch.Tensor) -> dict[str, torch.Tensor]:
        """features [B, input_dim], centroid [B, 3] → d̄ [B], grasp position [B, 3] (world), 6D rotation [B, 6]."""
        out = self.mlp(features)
        return {"dbar": out[:, 0], "position": out[:, 1:4] + centroid, "rotation6d": out[:, 4:]}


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


def graspability_loss(prediction: dict[str, torch.Tensor], target: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
    """The paper's weighted sum, and its parts for logging."""
    parts = {
        "distance": nn.functional.huber_loss(prediction["dbar"], target["dbar"]),
        "position": nn.functional.mse_loss(prediction["position"], target["position"]),
        "rotation": symmetric_rotation_mse(prediction["rotation6d"], target["rotation6d"]),
    }
    total = W_DISTANCE * parts["distance"] + W_POSITION * parts["position"] + W_ROTATION * parts["rotation"]
    return total, {k: float(v.detach()) for k, v in parts.items()}
