"""The success tolerances of the paper (§5.1), the one definition every check uses: the
settling of references, resting poses, the policies' success and the episodes' termination.
Alone in its module so that the batched field imports it without the simulator."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    position: float = 0.05
    """m from a reference."""
    angle: float = math.radians(15.0)
    """rad from a reference."""
    linvel: float = 0.01
    """m/s: at rest below it."""
    angvel: float = 0.1
    """rad/s: at rest below it."""

    def at_rest(self, linvel, angvel):
        """Elementwise: both speeds below their tolerance (numpy arrays or torch tensors)."""
        return (linvel < self.linvel) & (angvel < self.angvel)


SUCCESS = Tolerances()
