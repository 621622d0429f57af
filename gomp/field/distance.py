"""The graspability distance (paper §4.1–4.2): D from a pose to each reference by keypoints,
its hard, soft and anchored minimum over the references, d̄ = d̃ / L, and the success test."""

from __future__ import annotations

import math

import torch

from gomp_data.poses import rotation_angle
from gomp_data.success import SUCCESS, Tolerances

TAU = 0.01
"""Soft-min temperature (m). Ours: references whose D differs by more than a few centimetres
stop sharing weight, so d_soft stays within τ·log G ≈ 2.3 cm of d_anchor for G = 10."""
LAMBDA = 0.5
"""Anchor weight. Ours: half of D to the previous nearest reference, enough that switching to
another reference only pays when it is clearly nearer."""


def pose_distance(poses: torch.Tensor, refs: torch.Tensor, keypoints: torch.Tensor,
                  mask: torch.Tensor | None = None) -> torch.Tensor:
    """D(s, ŝ_i) = mean_k ‖T(s) p_k − T(ŝ_i) p_k‖: poses [B,4,4], refs [B,G,4,4], keypoints
    [B,K,3] → [B,G] (+inf where `mask` [B,G] is False).

    Computed as ‖(T(s) − T(ŝ_i)) p̃_k‖ with p̃ homogeneous, one einsum and an in-place norm over
    the last axis: 1.4 ms for 4096 × 10 × 8 on 2 cores, where transforming the keypoints by every
    pose took 10 ms and `torch.linalg.vector_norm` over a middle axis 60 ms."""
    difference = poses[:, None, :3, :] - refs[..., :3, :]  # [B,G,3,4]
    homogeneous = torch.cat([keypoints, torch.ones_like(keypoints[..., :1])], -1)  # [B,K,4]
    offsets = torch.einsum("bgij,bkj->bgki", difference, homogeneous)  # [B,G,K,3]
    D = offsets.square_().sum(-1).clamp_min_(1e-18).sqrt_().mean(-1)  # clamp: a finite gradient at D = 0
    return D if mask is None else D.masked_fill(~mask, math.inf)



def hard_min_distance(D: torch.Tensor) -> torch.Tensor:
    """d_anchor = min_i D_i (paper eq. 3): [B,G] → [B]."""
    return D.min(-1).values



def soft_min_distance(D: torch.Tensor, tau: float = TAU) -> torch.Tensor:
    """d_soft = −τ log Σ_i exp(−D_i / τ) (eq. 4), computed stably; ≤ d_anchor. τ = 0 is its
    limit, the hard minimum (the paper's hard-min ablation)."""
    if tau == 0:
        return hard_min_distance(D)
    return -tau * torch.logsumexp(-D / tau, dim=-1)



def anchored_distance(D: torch.Tensor, anchor_index: torch.Tensor, tau: float = TAU, lam: float = LAMBDA) -> torch.Tensor:
    """d̃ = d_soft + λ D(s, ŝ_{i*}) (eq. 5), with i* = `anchor_index` [B] from the previous step."""
    anchored = D.gather(-1, anchor_index[:, None].long()).squeeze(-1)
    return soft_min_distance(D, tau) + lam * anchored



def normalized(d: torch.Tensor, diagonal: torch.Tensor) -> torch.Tensor:
    """d̄ = d / L, with L the object's bounding-box diagonal: scale-free for the stopping rule."""
    return d / diagonal



def is_success(poses: torch.Tensor, refs: torch.Tensor, linvel: torch.Tensor, angvel: torch.Tensor,
               mask: torch.Tensor | None = None, tolerances: Tolerances = SUCCESS) -> torch.Tensor:
    """Paper §5.1 (`gomp_data.success`): within 5 cm and 15° of any reference, and at rest
    (< 0.01 m/s, < 0.1 rad/s; the teacher's curriculum passes looser speeds): [B] bool."""
    position = torch.linalg.vector_norm(poses[:, None, :3, 3] - refs[..., :3, 3], dim=-1)
    angle = rotation_angle(poses[:, None, :3, :3], refs[..., :3, :3])
    near = (position < tolerances.position) & (angle < tolerances.angle)
    if mask is not None:
        near &= mask
    return near.any(-1) & tolerances.at_rest(linvel, angvel)
