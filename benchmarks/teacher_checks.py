"""Short PPO runs that tell what the teacher's learning lacks (BENCHMARKS.md, issue 18).

    .venv/bin/python benchmarks/teacher_checks.py NAME ITERATIONS OVERRIDES [--graspsets OUT] [--objects a,b]

OVERRIDES is JSON: "cfg" (TeacherConfig fields), "env" (EnvConfig fields; reward_weights
defaults to the reach term alone, [1, 0]), "alg"/"actor"/"critic"/"runner" (merged into rsl_rl's
runner configuration; "actor": {"class_name": "MLPModel"} with "runner": {"obs_groups": {"actor":
["policy"], "critic": ["policy", "privileged"]}} is a state-only actor, which has rsl_rl's own
initialisation, not `start_still`) and "k2" (the manipulation potential's sharpness in place of
the paper's 200). Each run trains in
/tmp/teacher-checks/NAME and prints, by eighths of the run, the hand–object distance averaged over
every step and, over the episodes that ended, the success, tipped and off-table shares.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path

import numpy as np
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import gomp.envs.gomp_env as gomp_env
import gomp.runners.teacher as teacher
from gomp_data import shards

EIGHTHS = 8


def configured(overrides: dict):
    """`teacher.runner_config` with the overrides merged in."""
    base = teacher.runner_config

    def runner_config(config, goal: bool = False):
        cfg = copy.deepcopy(base(config, goal))
        for key in ("algorithm", "actor", "critic"):
            cfg[key].update(overrides.get("alg" if key == "algorithm" else key, {}))
        if cfg["actor"]["class_name"] == "MLPModel":
            for key in ("points", "point_widths"):
                cfg["actor"].pop(key, None)
        cfg.update(overrides.get("runner", {}))
        return cfg
    return runner_config


def with_sharpness(k2: float) -> None:
    """Every `GompEnv` made from now on shapes the manipulation reward with `k2`."""
    make = gomp_env.GompEnv.__init__

    def init(self, *args, **kwargs):
        make(self, *args, **kwargs)
        self.field.shaping["k2"] = k2
    gomp_env.GompEnv.__init__ = init


def by_eighths(values: list[float]) -> list[float]:
    return [float(f"{np.mean(part):.3g}") for part in np.array_split(np.asarray(values), EIGHTHS)]


def episode_shares(curve: list[dict], key: str) -> list[tuple[float | None, int]]:
    """The episode-weighted mean of `key` over each eighth of the curve, with its episode count."""
    out = []
    for part in np.array_split(np.arange(len(curve)), EIGHTHS):
        window = [curve[i] for i in part if curve[i][key] is not None]
        count = sum(p["episodes"] for p in window)
        out.append((round(sum(p[key] * p["episodes"] for p in window) / count, 3) if count else None, count))
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("name")
    parser.add_argument("iterations", type=int)
    parser.add_argument("overrides", type=json.loads)
    parser.add_argument("--graspsets", default="/tmp/prim-se3dif")
    parser.add_argument("--objects", help="training objects (default: the build's training split)")
    args = parser.parse_args()
    over = args.overrides
    teacher.runner_config = configured(over)
    if "k2" in over:
        with_sharpness(over["k2"])
    env = {"reward_weights": [1.0, 0.0]} | over.get("env", {})
    env["reward_weights"] = tuple(env["reward_weights"])
    out = Path("/tmp/teacher-checks") / args.name
    start = time.perf_counter()
    curve = teacher.train(shards.open(args.graspsets), out, teacher.TeacherConfig(iterations=args.iterations, **over.get("cfg", {})),
                          objects=args.objects.split(",") if args.objects else None, **env)
    events = EventAccumulator(str(out))
    events.Reload()
    result = {"name": args.name, "iterations": args.iterations, "overrides": over, "wall_s": round(time.perf_counter() - start, 1),
              "episodes": sum(p["episodes"] for p in curve),
              "step_reach_m": by_eighths([e.value for e in events.Scalars("/step/reach_m")]),
              "policy_std": by_eighths([e.value for e in events.Scalars("Model/mean_policy_std")]),
              "learning_rate": by_eighths([e.value for e in events.Scalars("Optimizer/learning_rate")])}
    result |= {key: episode_shares(curve, key) for key in ("success_rate", "tipped", "off_table", "final_reach_m")}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
