"""Which change of the physics ends the chatter of the shoulder's servos (BENCHMARKS.md, issue 18,
check Z3).

    .venv/bin/python benchmarks/servo_chatter.py --graspsets OUT [--objects small_cube] [--envs 16] [--steps 280] [--json FILE]

The memoryless pusher (`scripted_push.Feedback`) runs `--steps` control steps at the paper's
1/80 s, which leaves most of its arms with joints 1 and 3 turning against each other past
Franka's speed limits (`robot.QDOT_MAX`). From those states, each change below is made to a copy
of every model, the joint targets are held for 1 s, and an arm counts as chattering if a joint
is still over its limit in any of the next few physics steps (the chatter flips sign every step).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import mujoco
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from scripted_push import make_pusher  # noqa: E402

from gomp.envs import GompEnv  # noqa: E402
from gomp.envs.gomp_env import PAPER_TIMESTEP, overspeed  # noqa: E402

STEPS = {"1/100 s": 1 / 100, "1/120 s": 1 / 120, "1/160 s": 1 / 160, "1/320 s": 1 / 320}
"""The smaller physics steps tried, by name."""
CHANGES = ("none (1/80 s)", *STEPS, "armature 0.3", "servo damping on the joints", "no torque limits")


def changed(model: mujoco.MjModel, change: str, dofs: np.ndarray, ctrl: np.ndarray) -> mujoco.MjModel:
    """A copy of `model` with `change` (one of `CHANGES`) made to the arm (its `dofs`, actuators `ctrl`)."""
    model = copy.copy(model)
    if change in STEPS:
        model.opt.timestep = STEPS[change]
    elif change == "armature 0.3":
        model.dof_armature[dofs] = 0.3
    elif change == "servo damping on the joints":  # a joint's damping is never clipped with the servo's force
        model.dof_damping[dofs] -= model.actuator_biasprm[ctrl, 2]
        model.actuator_biasprm[ctrl, 2] = 0.0
    elif change == "no torque limits":
        model.actuator_forcelimited[ctrl] = 0
    return model


def chattering(model: mujoco.MjModel, data: mujoco.MjData, dofs: np.ndarray) -> bool:
    """Whether an arm is still over Franka's speed limits after 1 s at its held targets."""
    data = copy.copy(data)
    mujoco.mj_step(model, data, nstep=round(1.0 / model.opt.timestep))
    over = False
    for _ in range(8):
        mujoco.mj_step(model, data)
        over |= bool(overspeed(data.qvel[dofs]))
    return over


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--graspsets", required=True)
    parser.add_argument("--objects", default="small_cube")
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=280)
    parser.add_argument("--json")
    args = parser.parse_args()
    env = GompEnv(args.graspsets, args.envs, objects=args.objects.split(","), seed=1, approach="fixed", max_rise=0.005,
                  symmetric=True, rest_speeds=(0.01, 0.1), action_scale=(0.02, 0.03), timestep=PAPER_TIMESTEP)
    try:
        pusher = make_pusher(env, "feedback", 0.0, 6.0, 1)
        state, cloud = env.state(), env.get_observations()["cloud"].double().numpy()
        for _ in range(args.steps):
            observations, _, _, _ = env.step(torch.from_numpy(pusher.actions(state, cloud)).float())
            state, cloud = env.state(), observations["cloud"].double().numpy()
        dofs, ctrl = env.ik.dofs, env.objects[0].scene.arm_ctrl
        counts = {change: sum(chattering(changed(m, change, dofs, ctrl), d, dofs) for m, d in zip(env.models, env.data))
                  for change in CHANGES}
    finally:
        env.close()
    summary = {"arms": args.envs, "steps": args.steps, "objects": args.objects, "chattering_after_1_s_held": counts}
    print(json.dumps(summary, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
