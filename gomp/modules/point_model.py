"""The teacher's networks: rsl_rl's MLP model with a point-cloud encoder in front.

A `(B, P, 3)` observation group (the object's cloud) goes through a PointNet (Qi et al. 2017:
one MLP shared by every point, then a max over the points), centred on its own mean so that the
encoding holds the object's shape and orientation while its position comes in the state; `(B, D)`
groups are normalised and concatenated as rsl_rl's `MLPModel` does. The paper encodes the cloud
with CORN's patch tokens and cross-attention; this is the smaller stand-in for 2 CPU cores.
"""

from __future__ import annotations

import torch
import torch.nn as nn
from rsl_rl.models import MLPModel
from tensordict import TensorDict

POINT_WIDTHS = (32, 64)
POINTS = 64
"""Points of the cloud the encoder reads: the first of the observation's 512 (an area-uniform
sample, so its first points are one too). The encoder is most of a PPO update's cost on 2 CPU
cores: a minibatch step of 160 samples takes 35–42 ms at 128 points and widths (32, 64, 64),
17–19 ms at 64 points and (32, 64), 7–9 ms with no cloud (`benchmarks/teacher_update.py`); through
the full cloud at (64, 128, 128) an iteration took a minute."""


class PointNet(nn.Module):
    def __init__(self, widths: tuple[int, ...] = POINT_WIDTHS) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for width_in, width_out in zip((3, *widths[:-1]), widths):
            layers += [nn.Linear(width_in, width_out), nn.ELU()]
        self.mlp = nn.Sequential(*layers[:-1])  # no activation before the max
        self.output_dim = widths[-1]

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """(B, P, 3) → (B, output_dim)."""
        return self.mlp(points - points.mean(1, keepdim=True)).amax(1)


class PointCloudModel(MLPModel):
    """`MLPModel` whose 3D observation groups are point clouds, each with its own PointNet."""

    def __init__(self, obs: TensorDict, obs_groups: dict[str, list[str]], obs_set: str, output_dim: int,
                 hidden_dims: tuple[int, ...] | list[int] = (256, 256, 128), activation: str = "elu",
                 obs_normalization: bool = False, network_cfg: dict | None = None, distribution_cfg: dict | None = None,
                 point_widths: tuple[int, ...] = POINT_WIDTHS, points: int = POINTS) -> None:
        self._get_obs_dim(obs, obs_groups, obs_set)  # finds the cloud groups before the MLP is sized
        self.point_latent_dim = len(self.cloud_groups) * point_widths[-1]
        self.points = points
        super().__init__(obs, obs_groups, obs_set, output_dim, hidden_dims, activation, obs_normalization, network_cfg,
                         distribution_cfg)
        self.encoders = nn.ModuleDict({group: PointNet(tuple(point_widths)) for group in self.cloud_groups})
        if self.distribution is not None:
            start_still(self.mlp.output_layer, output_dim)

    def get_latent(self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state=None) -> torch.Tensor:
        clouds = [self.encoders[group](obs[group][:, :self.points]) for group in self.cloud_groups]
        return torch.cat([super().get_latent(obs), *clouds], dim=-1)

    def _get_obs_dim(self, obs: TensorDict, obs_groups: dict[str, list[str]], obs_set: str) -> tuple[list[str], int]:
        flat, self.cloud_groups = split_groups(obs, obs_groups[obs_set], obs_set)
        return flat, sum(obs[g].shape[-1] for g in flat)

    def _get_latent_dim(self) -> int:
        return self.obs_dim + self.point_latent_dim

    def as_jit(self) -> nn.Module:
        raise NotImplementedError("the point encoder has no TorchScript export; load the checkpoint with torch.load")

    def as_onnx(self) -> nn.Module:
        raise NotImplementedError("the point encoder has no ONNX export; load the checkpoint with torch.load")


def start_still(layer: nn.Linear, outputs: int) -> None:
    """The first `outputs` outputs of a fresh network's last layer (the action mean) set near zero.
    PyTorch's default initialisation left the teacher's mean action at a fixed offset of about
    0.1 in x and y, the same in every state (it varied by 0.01 across states): 6 mm a step, which
    carried the hand a metre from the object in an episode and took PPO some 200 iterations to
    undo (BENCHMARKS.md, issue 18). Scaled small rather than zeroed, so that the gradient still
    reaches the layers below."""
    with torch.no_grad():
        layer.weight[:outputs] *= 0.01
        layer.bias[:outputs] = 0.0


def split_groups(obs: TensorDict, groups: list[str], obs_set: str) -> tuple[list[str], list[str]]:
    """An observation set's (B, D) groups, which rsl_rl's models concatenate and normalise, and
    its (B, P, 3) point-cloud groups, which go through an encoder."""
    flat = [g for g in groups if obs[g].dim() == 2]
    clouds = [g for g in groups if obs[g].dim() == 3 and obs[g].shape[-1] == 3]
    if len(flat) + len(clouds) != len(groups):
        raise ValueError(f"{obs_set}: every group must be (B, D) or a (B, P, 3) point cloud")
    return flat, clouds
