"""The teacher's actor cloned from the hand-coded pusher, as a start for PPO (BENCHMARKS.md,
issue 18, check Z).

    .venv/bin/python benchmarks/warm_start.py --graspsets OUT --objects a,b --out DIR [--envs 32] [--steps 200000] \
        [--dagger 0] [--dagger-steps 100000] [--noise 0.2] [--std 0.3] [--epochs 30] [--dagger-epochs N] \
        [--controller phased|feedback] [--env '{"approach": "fixed", ...}']

The pusher (`scripted_push.Pusher`, or with `--controller feedback` the memoryless
`scripted_push.Feedback`) reads the privileged state, the reference nearest the object;
the actor does not: it sees what PPO's actor sees (`policy`, `cloud`), so what it learns to copy
it must infer from the object's pose and shape. The steps of the pusher's successful episodes are
the demonstrations and its commands their labels. The commands executed carry Gaussian noise
(`--noise`; DART, Laskey et al. 2017): the demonstrations then hold the states a slightly wrong
actor reaches and how the pusher recovers from them, and the previous action in the observation
no longer gives the label away. The actor (the teacher's network, `runner_config`) is fit to the
labels by mean squared error on its mean action with its std set to `--std`, and written as a
policy file, `DIR/teacher.pt`: `gomp eval --task teacher` measures it, `gomp train --init` starts
PPO from it, at the stage of the curricula `--env` gives (`rest_speeds`, `action_scale`). With `--dagger K`, K rounds follow: the actor acts, the pusher labels the states it
reaches (all of them), and the actor is fit again to all the labels so far (DAgger), so that it
learns what to do where its own mistakes take it. It did not, with either pusher: the actor's
success fell from 4.7% to 0.9% in two rounds with the phased one, whose command depends on a
phase the actor cannot see (check Z), and from 12.5% to 0.9% and from 21.6% to 7.3% in one
round with the two versions of the memoryless one (check Z2). `DIR/demonstrations.json` holds each
collection's episodes (the pusher's, then the actor's after each fit: a measure of the clone
as it goes) and each fit's losses.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from rsl_rl.utils import resolve_class
from tensordict import TensorDict

sys.path.insert(0, str(Path(__file__).parent))
from scripted_push import CONTROLLERS, Feedback, Pusher, make_pusher  # noqa: E402

from gomp.envs import GompEnv  # noqa: E402
from gomp.modules.point_model import POINTS  # noqa: E402
from gomp.runners.teacher import POLICY, TeacherConfig, goal_conditioned, policy_file, run_record, runner_config  # noqa: E402
from gomp_data.shards import GraspSets  # noqa: E402


def collect(env: GompEnv, expert: Pusher | Feedback, steps: int, noise: float, rng: np.random.Generator,
            actor: torch.nn.Module | None = None) -> tuple[TensorDict, torch.Tensor, list[dict]]:
    """About `steps` env-steps with noisy execution: the actor's observations (`policy`, the
    cloud's first POINTS) labelled with the pusher's commands, and every episode that ended.
    Without `actor` the pusher acts and only the steps of its successful episodes are kept; with
    one, the actor acts (its mean action) and every step is kept, the pusher's command at the
    state the actor reached being the label (DAgger, Ross et al. 2011)."""
    observed: dict[str, list] = {"policy": [], "cloud": []}
    commanded = []
    start = np.zeros(env.num_envs, dtype=int)  # the step each environment's episode began at
    kept: list[tuple[int, int]] = []  # (step, environment) of the demonstrations
    episodes: list[dict] = []
    obs, state = env.get_observations(), env.state()
    for i in range(env.num_envs):
        expert.replan(i, state["T_obj"][i], obs["cloud"][i].double().numpy())
    for t in range(steps // env.num_envs):
        command = expert.actions(state, obs["cloud"].double().numpy())
        seen = {"policy": obs["policy"], "cloud": obs["cloud"][:, :POINTS].clone()}  # not a view that keeps the whole cloud
        for group, value in seen.items():
            observed[group].append(value)
        commanded.append(torch.from_numpy(command).float())
        if actor is not None:
            with torch.no_grad():
                acted = actor(TensorDict(seen, batch_size=[env.num_envs])).numpy()
        else:
            acted = command
        executed = np.clip(acted + noise * rng.standard_normal(command.shape), -1, 1)
        obs, _, done, _ = env.step(torch.from_numpy(executed).float())
        state = env.state()
        for e in env.episodes:
            i = e["env"]
            if actor is not None or (e["success"] and not e["unstable"]):
                kept += [(s, i) for s in range(start[i], t + 1)]
            start[i] = t + 1
            episodes.append({k: e[k] for k in ("object_id", "start", "success", "unstable", "steps")})
        env.episodes.clear()
        for i in np.flatnonzero(done.numpy()):
            expert.replan(i, state["T_obj"][i], obs["cloud"][i].double().numpy())
    steps_at, envs_at = (torch.tensor(c) for c in zip(*kept)) if kept else (torch.zeros(0, dtype=torch.long),) * 2
    demonstrations = TensorDict({k: torch.stack(v)[steps_at, envs_at] for k, v in observed.items()}, batch_size=[len(kept)])
    return demonstrations, torch.stack(commanded)[steps_at, envs_at], episodes


def fit(actor: torch.nn.Module, obs: TensorDict, labels: torch.Tensor, epochs: int, batch: int, lr: float) -> list[float]:
    """The actor's mean action fit to `labels` (mean squared error, Adam); the mean loss of each epoch."""
    actor.train()
    optimiser = torch.optim.Adam([p for n, p in actor.named_parameters() if "std" not in n], lr=lr)
    losses = []
    for _ in range(epochs):
        order, total = torch.randperm(len(labels)), 0.0
        for chunk in order.split(batch):
            loss = (actor(obs[chunk]) - labels[chunk]).square().mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(chunk)
        losses.append(total / len(labels))
    return losses


def outcomes(episodes: list[dict], who: str) -> dict:
    """Who acted in a collection, its episodes and success rate, overall and per object."""
    by_object: dict[str, list] = {}
    for e in episodes:
        by_object.setdefault(e["object_id"], []).append(e["success"])
    return {"acting": who, "episodes": len(episodes), "success_rate": float(np.mean([e["success"] for e in episodes])),
            "objects": {k: {"episodes": len(v), "success_rate": float(np.mean(v))} for k, v in sorted(by_object.items())}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--graspsets", required=True)
    parser.add_argument("--objects")
    parser.add_argument("--out", required=True)
    parser.add_argument("--envs", type=int, default=32)
    parser.add_argument("--steps", type=int, default=200_000, help="env-steps of the pusher")
    parser.add_argument("--dagger", type=int, default=0, help="rounds of the actor acting, the pusher labelling")
    parser.add_argument("--controller", choices=CONTROLLERS, default="phased",
                        help="the pusher copied: the state machine, or the pusher read from the state alone")
    parser.add_argument("--dagger-steps", type=int, default=100_000, help="env-steps of the actor a round")
    parser.add_argument("--noise", type=float, default=0.2, help="std of the noise on the executed commands")
    parser.add_argument("--std", type=float, default=0.3, help="the cloned policy's action std")
    parser.add_argument("--epochs", type=int, default=30, help="passes over the demonstrations at each fit")
    parser.add_argument("--dagger-epochs", type=int,
                        help="passes at each fit after a DAgger round (the actor goes on from its last fit); default --epochs")
    parser.add_argument("--batch", type=int, default=512)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--env", default='{}', help="EnvConfig fields, JSON: those of the PPO run it starts")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sets, env_config, rng = GraspSets(args.graspsets), json.loads(args.env), np.random.default_rng(args.seed)
    if goal_conditioned(env_config):
        parser.error("--env: the clone is the graspability teacher's actor, which reads no target; drop the objective")
    env = GompEnv(sets, args.envs, objects=args.objects.split(",") if args.objects else None, seed=args.seed, **env_config)
    expert = make_pusher(env, args.controller, 0.0, 6.0, args.seed)
    began = time.perf_counter()
    try:
        obs, labels, episodes = collect(env, expert, args.steps, args.noise, rng)
        rounds = [outcomes(episodes, "pusher") | {"demonstrations": len(labels)}]
        config = TeacherConfig(envs=args.envs, init_std=args.std, seed=args.seed)
        cfg = runner_config(config)
        actor_class, actor_cfg = resolve_class(cfg["actor"])
        actor = actor_class(obs[:1], cfg["obs_groups"], "actor", 6, **actor_cfg)
        actor.update_normalization(obs)
        rounds[-1]["losses"] = fit(actor, obs, labels, args.epochs, args.batch, args.lr)
        for fitted in range(args.dagger):
            more, more_labels, episodes = collect(env, expert, args.dagger_steps, args.noise, rng, actor=actor)
            actor.update_normalization(more)
            obs, labels = torch.cat([obs, more]), torch.cat([labels, more_labels])
            rounds.append(outcomes(episodes, f"actor after fit {fitted}") | {"demonstrations": len(labels)})
            rounds[-1]["losses"] = fit(actor, obs, labels, args.dagger_epochs or args.epochs, args.batch, args.lr)
            print(json.dumps({k: v for k, v in rounds[-1].items() if k != "objects"} | {"losses": rounds[-1]["losses"][-1]}))
        torch.save(policy_file({k: v.detach().clone() for k, v in actor.state_dict().items()},
                               run_record(sets, env, config, env_config), 0, env.rest_speeds, env.action_scale), out / POLICY)
    finally:
        env.close()
    summary = {"command": " ".join(sys.argv), "seconds": time.perf_counter() - began, "rounds": rounds}
    (out / "demonstrations.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps([{k: v for k, v in r.items() if k != "objects"} | {"losses": [r["losses"][0], r["losses"][-1]]}
                      for r in rounds], indent=1))


if __name__ == "__main__":
    main()
