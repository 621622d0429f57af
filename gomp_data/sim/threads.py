"""MuJoCo data per rollout thread, shared by every batched simulation."""

from __future__ import annotations

import os

import mujoco


def thread_data(model: mujoco.MjModel, threads: int = 0) -> list[mujoco.MjData]:
    """One MjData per rollout thread: `threads`, else $GOMP_DATA_THREADS (1 inside a build's
    worker processes, where the pool is the parallelism), else one per core."""
    n = threads or int(os.environ.get("GOMP_DATA_THREADS", 0)) or os.cpu_count() or 1
    return [mujoco.MjData(model) for _ in range(n)]
