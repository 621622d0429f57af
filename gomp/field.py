"""The graspability field, its rewards and the stopping rule (paper §4.1–4.3 and appendix), batched.

Everything works on tensors with a leading batch of environments, on any device, with no Python
loop over environments or references. Distances are in metres; `normalized` divides by the
bounding-box diagonal L. Objects with fewer references than the batch's G pad `refs` and pass a
`mask` (False for padding), which makes those distances +inf.

Constants the paper gives (appendix, reward table): k1 = 0.3, k2 = 200, β = γ = 0.995,
w_reach = 0.2, w_manip = 1.0, and the success tolerances of §5.1 (`gomp_data.success`). It gives none for τ, λ, ε
or K; the defaults here are ours, with the reason beside each. It gives no success bonus or
terminal reward either; CORN, whose shaping it follows, adds 1 on success (SUCCESS_BONUS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from gomp_data.poses import rotation_angle
from gomp_data.success import SUCCESS, Tolerances

K1, K2, BETA, GAMMA = 0.3, 200.0, 0.995, 0.995
W_REACH, W_MANIP = 0.2, 1.0
SUCCESS_BONUS = 1.0
"""CORN's reward on success (REFERENCES.md). With shaping alone a teacher run learned to push
objects off the workspace: each step's reward is slightly negative (−(1 − γ)φ), so ending early
paid more than the few hundredths a success is worth in φ (BENCHMARKS.md, issue 18)."""
TAU = 0.01
"""Soft-min temperature (m). Ours: references whose D differs by more than a few centimetres
stop sharing weight, so d_soft stays within τ·log G ≈ 2.3 cm of d_anchor for G = 10."""
LAMBDA = 0.5
"""Anchor weight. Ours: half of D to the previous nearest reference, enough that switching to
another reference only pays when it is clearly nearer."""
EPSILON = 0.1
"""Stopping threshold on d̄ = d̃ / L. Ours, to be set from the transition validation; 0.1 L is
about the paper's 5 cm success tolerance for a 0.5 m diagonal."""
WINDOW = 5
"""K, the stopping window (steps). Ours: a few control steps of consistently low distance."""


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
    """d_soft = −τ log Σ_i exp(−D_i / τ) (eq. 4), computed stably; ≤ d_anchor."""
    return -tau * torch.logsumexp(-D / tau, dim=-1)


def anchored_distance(D: torch.Tensor, anchor_index: torch.Tensor, tau: float = TAU, lam: float = LAMBDA) -> torch.Tensor:
    """d̃ = d_soft + λ D(s, ŝ_{i*}) (eq. 5), with i* = `anchor_index` [B] from the previous step."""
    anchored = D.gather(-1, anchor_index[:, None].long()).squeeze(-1)
    return soft_min_distance(D, tau) + lam * anchored


def normalized(d: torch.Tensor, diagonal: torch.Tensor) -> torch.Tensor:
    """d̄ = d / L, with L the object's bounding-box diagonal: scale-free for the stopping rule."""
    return d / diagonal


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


def terminal_reward(d_prev: torch.Tensor, k1: float = K1, k2: float = K2, beta: float = BETA) -> torch.Tensor:
    """The shaping's last step into a terminal failure: its potential is 0 (Ng et al. 1999), so
    r = −φ(d_t) and ending an episode early cannot undo the γ-drift the steps before it paid."""
    return -potential(d_prev, k1, k2, beta)


def total_reward(reach: torch.Tensor, manip: torch.Tensor, w_reach: float = W_REACH, w_manip: float = W_MANIP) -> torch.Tensor:
    """r_t = w_r r_reach + w_m r_manip (appendix)."""
    return w_reach * reach + w_manip * manip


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


class StoppingRule:
    """Stop when the maximum of d̄ over the last K steps is below ε (eq. 8), per environment."""

    def __init__(self, num_envs: int, window: int = WINDOW, epsilon: float = EPSILON, device=None) -> None:
        self.epsilon = epsilon
        self.history = torch.full((num_envs, window), math.inf, device=device)
        self.step_index = 0

    def reset(self, env_ids: torch.Tensor | None = None) -> None:
        """Forget the window of these environments (all by default), e.g. at an episode start."""
        self.history[slice(None) if env_ids is None else env_ids] = math.inf

    def update(self, dbar: torch.Tensor) -> torch.Tensor:
        """Record this step's d̄ [B] (true or predicted) and return whether to stop [B]."""
        self.history[:, self.step_index % self.history.shape[1]] = dbar
        self.step_index += 1
        return self.history.max(-1).values < self.epsilon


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
