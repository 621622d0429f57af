"""The teacher's rewards (paper §4.3, appendix "Reward Formulation"): potential-based shaping on
the graspability distance and on the hand's distance to the object.

Constants the paper gives (appendix, reward table): k1 = 0.3, k2 = 200, β = γ = 0.995,
w_reach = 0.2, w_manip = 1.0. It gives no success bonus; CORN, whose shaping
it follows, adds 1 on success (SUCCESS_BONUS).
"""

from __future__ import annotations

import math

import torch

K1, K2, BETA, GAMMA = 0.3, 200.0, 0.995, 0.995
W_REACH, W_MANIP = 0.2, 1.0
SUCCESS_BONUS = 1.0
"""CORN's reward on success (REFERENCES.md). With shaping alone a teacher run learned to push
objects off the workspace: each step's reward is slightly negative (−(1 − γ)φ), so ending early
paid more than the few hundredths a success is worth in φ (BENCHMARKS.md, issue 18)."""


def potential(d: torch.Tensor, k1: float = K1, k2: float = K2, beta: float = BETA) -> torch.Tensor:
    """φ(d) = k1 β^(k2 d): decreasing in d, k1 at d = 0."""
    return k1 * torch.exp(d * (k2 * math.log(beta)))


def shaped_reward(d_prev: torch.Tensor, d_next: torch.Tensor, gamma: float = GAMMA, k1: float = K1, k2: float = K2,
                  beta: float = BETA) -> torch.Tensor:
    """r = γ φ(d_{t+1}) − φ(d_t) (eq. 7): potential-based shaping, positive when the distance falls."""
    return gamma * potential(d_next, k1, k2, beta) - potential(d_prev, k1, k2, beta)


def reaching_reward(dist_prev: torch.Tensor, dist_next: torch.Tensor, gamma: float = GAMMA, k1: float = K1,
                    k2: float = K2, beta: float = BETA) -> torch.Tensor:
    """The appendix's reaching term: the same shaping on the end-effector's distance to the object centre."""
    return shaped_reward(dist_prev, dist_next, gamma, k1, k2, beta)


def total_reward(reach: torch.Tensor, manip: torch.Tensor, w_reach: float = W_REACH, w_manip: float = W_MANIP) -> torch.Tensor:
    """r_t = w_r r_reach + w_m r_manip (appendix)."""
    return w_reach * reach + w_manip * manip
