"""The paper's student (§4.5, appendix "Policy Architecture"): what the cameras see and the robot
knows of itself, through a recurrent core, to an action, its own graspability and a grasp.

An rsl_rl `RNNModel`: each control step the partial cloud (the set's one (B, P, 3) group) goes
through the shared `CloudEncoder` and is joined by the set's flat groups, normalised (joint
positions, TCP pose, previous action); a GRU (2 layers of 128) carries what partial views do not
show at once; the MLP after it gives the action (the mean of the Gaussian that imitates the
teacher) and the shared `GraspabilityHeads` give d̄ and the grasp to execute when the stopping
rule fires, kept in `graspability` after each call. It runs step by step, as rsl_rl's
distillation and a deployed policy call it (not PPO's padded-trajectory batches).
`student_loss` is the paper's: MSE to the teacher's action + 100·Huber(d̄) + 100·MSE(grasp
position) + 10·MSE(6D rotation), the grasp targets the nearest reference's grasp moved with the
object.
"""

from __future__ import annotations

import torch
from rsl_rl.models import MLPModel, RNNModel
from rsl_rl.modules import RNN
from tensordict import TensorDict
from torch import nn

from gomp.modules.graspability import CloudEncoder, GraspabilityHeads, graspability_loss
from gomp.modules.point_model import split_groups


class StudentModel(RNNModel):
    def __init__(self, obs: TensorDict, obs_groups: dict[str, list[str]], obs_set: str, output_dim: int,
                 hidden_dims: tuple[int, ...] | list[int] = (128,), activation: str = "elu", obs_normalization: bool = True,
                 network_cfg: dict | None = None, distribution_cfg: dict | None = None, rnn_hidden_dim: int = 128,
                 rnn_num_layers: int = 2, cloud_widths: tuple[int, ...] | list[int] = (64, 128, 256), head: int = 128) -> None:
        super().__init__(obs, obs_groups, obs_set, output_dim, hidden_dims, activation, obs_normalization, network_cfg,
                         distribution_cfg, "gru", rnn_hidden_dim, rnn_num_layers)
        if len(self.cloud_groups) != 1:
            raise ValueError(f"{obs_set}: the student reads one point-cloud group, not {self.cloud_groups}")
        self.encoder = CloudEncoder(tuple(cloud_widths))
        self.rnn = RNN(self.obs_dim + self.encoder.output_dim, rnn_hidden_dim, rnn_num_layers, "gru")  # the cloud's features too
        self.heads = GraspabilityHeads(rnn_hidden_dim, head)
        self.graspability: dict[str, torch.Tensor] = {}
        """The last call's d̄ [B], grasp position [B, 3] (world) and 6D rotation [B, 6]."""

    def get_latent(self, obs: TensorDict, masks: torch.Tensor | None = None, hidden_state=None) -> torch.Tensor:
        if masks is not None:
            raise NotImplementedError("the student runs step by step (distillation, deployment), not on padded trajectories")
        features, centroid = self.encoder(obs[self.cloud_groups[0]])
        latent = self.rnn(torch.cat([MLPModel.get_latent(self, obs), features], -1)).squeeze(0)
        self.graspability = self.heads(latent, centroid)
        return latent

    def _get_obs_dim(self, obs: TensorDict, obs_groups: dict[str, list[str]], obs_set: str) -> tuple[list[str], int]:
        flat, self.cloud_groups = split_groups(obs, obs_groups[obs_set], obs_set)
        return flat, sum(obs[g].shape[-1] for g in flat)

    def as_jit(self) -> nn.Module:
        raise NotImplementedError("the cloud encoder has no TorchScript export; load the checkpoint with torch.load")

    def as_onnx(self) -> nn.Module:
        raise NotImplementedError("the cloud encoder has no ONNX export; load the checkpoint with torch.load")


def student_loss(actions: torch.Tensor, graspability: dict[str, torch.Tensor], teacher_actions: torch.Tensor,
                 target: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
    """The paper's distillation loss for one step of a batch of environments, and its parts:
    the student's actions and graspability against the teacher's actions and the field's d̄,
    grasp position and 6D rotation (`target`)."""
    behaviour = nn.functional.mse_loss(actions, teacher_actions)
    field, parts = graspability_loss(graspability, target)
    return behaviour + field, {"action": float(behaviour.detach()), **parts}
