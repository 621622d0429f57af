"""The graspability field (paper §4.1–4.3 and appendix), batched: the distance to a set of
reference poses (`distance`), the rewards on it (`rewards`), the stopping rule (`stopping`),
and `GraspabilityField`, which carries them through an episode for a batch of environments.

Everything works on tensors with a leading batch of environments, on any device, with no Python
loop over environments or references. Distances are in metres; `normalized` divides by the
bounding-box diagonal L. Objects with fewer references than the batch's G pad `refs` and pass a
`mask` (False for padding), which makes those distances +inf. The paper gives no τ, λ, ε or K;
the defaults are ours, with the reason beside each. The field network and the states it trains
on are `gomp.field.network` and `gomp.field.states`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from gomp.field.distance import (LAMBDA, TAU, anchored_distance, hard_min_distance, is_success, normalized,
                                 pose_distance, soft_min_distance)
from gomp.field.rewards import (BETA, GAMMA, K1, K2, SUCCESS_BONUS, W_MANIP, W_REACH, potential, reaching_reward,
                                shaped_reward, total_reward)
from gomp.field.stopping import EPSILON, WINDOW, StoppingRule

__all__ = ["BETA", "EPSILON", "GAMMA", "K1", "K2", "LAMBDA", "SUCCESS_BONUS", "TAU", "WINDOW", "W_MANIP", "W_REACH",
           "FieldStep", "GraspabilityField", "StoppingRule", "anchored_distance", "hard_min_distance", "is_success",
           "normalized", "pose_distance", "potential", "reaching_reward", "shaped_reward", "soft_min_distance",
           "total_reward"]


@dataclass
class FieldStep:
    distance: torch.Tensor
    """d̃ [B], metres."""
    normalized: torch.Tensor
    """d̄ = d̃ / L [B]."""
    reward: torch.Tensor
    """γ φ(d̃_t) − φ(d̃_{t−1}) [B]; after a reset, d̃_{t−1} is the initial pose's."""
    anchor: torch.Tensor
    """i*, the nearest reference now: the next step's anchor [B]."""
    stop: torch.Tensor
    """The stopping rule on d̄ [B]."""


class GraspabilityField:
    """The field for a batch of environments, each with its object's references and keypoints.

    Carries the anchor index i* (the nearest reference of the previous step), the previous d̃
    for the shaped reward, and the stopping window. Call `reset` at episode starts, `step` after
    every control step.
    """

    def __init__(self, refs: torch.Tensor, keypoints: torch.Tensor, diagonal: torch.Tensor,
                 mask: torch.Tensor | None = None, tau: float = TAU, lam: float = LAMBDA, window: int = WINDOW,
                 epsilon: float = EPSILON, gamma: float = GAMMA, k1: float = K1, k2: float = K2, beta: float = BETA) -> None:
        self.refs, self.keypoints, self.diagonal, self.mask = refs, keypoints, diagonal, mask
        self.tau, self.lam = tau, lam
        self.shaping = dict(gamma=gamma, k1=k1, k2=k2, beta=beta)
        batch = refs.shape[0]
        self.anchor = torch.zeros(batch, dtype=torch.long, device=refs.device)
        self.previous = torch.zeros(batch, dtype=refs.dtype, device=refs.device)
        self.stopping = StoppingRule(batch, window, epsilon, device=refs.device)

    def distances(self, poses: torch.Tensor) -> torch.Tensor:
        return pose_distance(poses, self.refs, self.keypoints, self.mask)

    def reset(self, poses: torch.Tensor, env_ids: torch.Tensor | None = None) -> None:
        """Start episodes: the anchor becomes the nearest reference to the initial pose."""
        ids = torch.arange(len(self.anchor), device=self.anchor.device) if env_ids is None else env_ids
        D = pose_distance(poses[ids], self.refs[ids], self.keypoints[ids], None if self.mask is None else self.mask[ids])
        self.anchor[ids] = D.argmin(-1)
        self.previous[ids] = anchored_distance(D, self.anchor[ids], self.tau, self.lam)
        self.stopping.reset(ids)

    def step(self, poses: torch.Tensor) -> FieldStep:
        """Evaluate the new poses [B,4,4] against the previous anchor, then move the anchor."""
        D = self.distances(poses)
        d = anchored_distance(D, self.anchor, self.tau, self.lam)
        reward = shaped_reward(self.previous, d, **self.shaping)
        self.previous = d
        self.anchor = D.argmin(-1)
        dbar = normalized(d, self.diagonal)
        return FieldStep(d, dbar, reward, self.anchor.clone(), self.stopping.update(dbar))
