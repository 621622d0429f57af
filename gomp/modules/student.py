"""The paper's student (§4.5, appendix "Policy Architecture"): what the cameras see and the robot
knows of itself, through a recurrent core, to an action, its own graspability and a grasp.

Each control step the partial cloud goes through the shared `CloudEncoder` and is joined by the
robot's state (joint positions, TCP pose, previous action); a GRU (2 layers of 128) carries what
partial views do not show at once; from its output one head gives the action (the mean of the
teacher-imitating Gaussian) and the shared `GraspabilityHeads` give d̄ and the grasp to execute
when the stopping rule fires. `student_loss` is the paper's distillation loss: MSE to the
teacher's action + 100·Huber(d̄) + 100·MSE(grasp position) + 10·MSE(6D rotation), the grasp
targets being the nearest reference's grasp moved with the object.
"""

from __future__ import annotations

import torch
from torch import nn

from gomp.modules.graspability import CloudEncoder, GraspabilityHeads, graspability_loss


class StudentModel(nn.Module):
    def __init__(self, state_dim: int, actions: int = 6, widths: tuple[int, ...] = (64, 128, 256), hidden: int = 128,
                 layers: int = 2, head: int = 128) -> None:
        super().__init__()
        self.encoder = CloudEncoder(widths)
        self.core = nn.GRU(self.encoder.output_dim + state_dim, hidden, num_layers=layers)
        self.action = nn.Sequential(nn.Linear(hidden, head), nn.ELU(), nn.Linear(head, actions))
        self.heads = GraspabilityHeads(hidden, head)

    def forward(self, clouds: torch.Tensor, state: torch.Tensor, memory: torch.Tensor | None = None
                ) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """clouds [T, B, P, 3] (world frame) and state [T, B, S] over T steps of B environments,
        from `memory` [layers, B, hidden] (zeros when None) → per step the action [T, B, A], d̄
        [T, B], grasp position [T, B, 3] and 6D rotation [T, B, 6], and the memory after."""
        steps, batch = clouds.shape[:2]
        features, centroid = self.encoder(clouds.flatten(0, 1))
        out, memory = self.core(torch.cat([features.view(steps, batch, -1), state], -1), memory)
        graspability = self.heads(out.flatten(0, 1), centroid)
        prediction = {k: v.view(steps, batch, *v.shape[1:]) for k, v in graspability.items()}
        return {"action": self.action(out), **prediction}, memory


def student_loss(prediction: dict[str, torch.Tensor], target: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
    """The paper's distillation loss over every step and environment of a batch, and its parts:
    `target` holds the teacher's `action` and the field's `dbar`, `position`, `rotation6d`."""
    flat = {k: v.flatten(0, 1) for k, v in prediction.items()}
    graspability, parts = graspability_loss(flat, {k: v.flatten(0, 1) for k, v in target.items() if k != "action"})
    behaviour = nn.functional.mse_loss(flat["action"], target["action"].flatten(0, 1))
    return behaviour + graspability, {"action": float(behaviour.detach()), **parts}
