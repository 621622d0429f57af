"""The field network: reads a partial point cloud and predicts graspability (paper §4.3, appendix).

The shared cloud encoder and graspability heads (`gomp.modules.graspability`: a PointNet over
the 512 points, then d̄ and the grasp of the nearest reference, with the paper's losses) trained
on static states (`gomp.field.states`); the student (`gomp.modules.student`) has the same two
around its recurrent core.

One head regresses one grasp, so it averages the grasps of references the cloud cannot tell
apart: for a bowl, any point of its rim, and it predicts the bowl's centre (BENCHMARKS.md, issue
7, has this and the K-hypothesis head that was tried for it and did worse overall).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from gomp.modules.graspability import CloudEncoder, GraspabilityHeads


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
        self.encoder = CloudEncoder(config.widths)
        self.heads = GraspabilityHeads(self.encoder.output_dim, config.head)

    def forward(self, clouds: torch.Tensor) -> dict[str, torch.Tensor]:
        """clouds [B, N, 3] world frame → d̄ [B], grasp position [B, 3] (world), 6D rotation [B, 6]."""
        return self.heads(*self.encoder(clouds))
