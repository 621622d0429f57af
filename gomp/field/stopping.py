"""The stopping rule (paper eq. 8): manipulation ends when d̄ stays below ε for K steps."""

from __future__ import annotations

import math

import torch

EPSILON = 0.1
"""Stopping threshold on d̄ = d̃ / L for a student without its own (a trained one's is chosen from
its closed loop, `gomp.runners.stopping_choice`); 0.1 L is about the paper's 5 cm success tolerance
for a 0.5 m diagonal, and the field network's transition validation chose 0.091."""
WINDOW = 5
"""K, the stopping window (steps), likewise: a few control steps of consistently low distance."""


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
