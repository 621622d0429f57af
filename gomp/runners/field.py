"""`gomp train --task field`: samples from a build's graspable sets, training, checkpoints, loss plot.

The network trains on the objects of the build's training split and keeps the checkpoint of
the best loss on its validation split (`OUT/split.json`, the split every trainer uses). Each
object gives `states` states (half random resting poses, half perturbed references, see
`gomp.field.states`), each seen as one partial cloud. The checkpoint holds the weights, the network
and training configuration, the split, the build and shard hashes it was trained on, and the
loss history.
"""

from __future__ import annotations

import json
import pickle
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from gomp.field.network import FieldNet, FieldNetConfig
from gomp.modules.graspability import graspability_loss, targets
from gomp.envs.observations import partial_cloud
from gomp.field.states import object_states
from gomp_data.errors import ConfigError
from gomp_data.plots import plot_losses
from gomp_data.seeds import derive_seed
from gomp_data.shards import GraspSets
from gomp_data.sim import SimObject


@dataclass(frozen=True)
class TrainConfig:
    states: int = 200
    """States per object (half resting, half perturbed references)."""
    epochs: int = 30
    batch_size: int = 64
    learning_rate: float = 1e-3
    seed: int = 0


def samples(sets: GraspSets, object_ids: list[str], states: int, seed: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Partial clouds [M, 512, 3] of every object's states, and their targets."""
    clouds, dbar, grasps = [], [], []
    for object_id in object_ids:
        record = sets.record(object_id)
        rng = np.random.default_rng(derive_seed(seed, object_id, "field-states"))
        obj = SimObject(sets.local_assets(object_id))
        s = object_states(record, obj, states // 2, states - states // 2, rng)
        clouds += [partial_cloud(obj.mesh, T, rng) for T in s.T_world_obj]
        dbar.append(s.dbar)
        grasps.append(s.T_world_grasp)
    return torch.from_numpy(np.stack(clouds)), targets(np.concatenate(dbar), np.concatenate(grasps))


def _batches(n: int, size: int, generator: torch.Generator | None):
    order = torch.randperm(n, generator=generator) if generator is not None else torch.arange(n)
    return [order[i:i + size] for i in range(0, n, size)]


def evaluate(net: FieldNet, clouds: torch.Tensor, target: dict[str, torch.Tensor], batch_size: int) -> float:
    net.eval()
    total = 0.0
    with torch.no_grad():
        for idx in _batches(len(clouds), batch_size, None):
            value, _ = graspability_loss(net(clouds[idx]), {k: v[idx] for k, v in target.items()})
            total += float(value) * len(idx)
    return total / len(clouds)


def train(sets: GraspSets, out: Path, config: TrainConfig = TrainConfig(), net_config: FieldNetConfig = FieldNetConfig(),
          progress: Callable[[int, float, float], None] | None = None) -> dict:
    """Train on the build's training split, keep the checkpoint of the best loss on its validation
    split at `out`, plot the losses beside it."""
    torch.manual_seed(config.seed)
    recorded = sets.split()
    training, validation = ([i for i in recorded.side(side) if i in sets.object_ids] for side in ("training", "validation"))
    if not training or not validation:
        raise ConfigError(f"{sets.url}: {len(training)} training and {len(validation)} validation objects with references "
                          "in its split; the field network needs one or more of each")
    train_x, train_y = samples(sets, training, config.states, config.seed)
    val_x, val_y = samples(sets, validation, config.states, config.seed + 1)
    net = FieldNet(net_config)
    optimiser = torch.optim.Adam(net.parameters(), lr=config.learning_rate)
    generator = torch.Generator().manual_seed(config.seed)
    history: dict[str, list[float]] = {"train": [], "validation": []}
    best = float("inf")
    meta = {"task": "field", "graspsets": sets.url, "config": asdict(config), "net": net_config.to_dict(), "split": recorded.to_dict(), "training_objects": training,
            "validation_objects": validation, "shards": {s["path"]: s["sha256"] for s in sets.shards}}
    for epoch in range(config.epochs):
        net.train()
        running = 0.0
        for idx in _batches(len(train_x), config.batch_size, generator):
            value, _ = graspability_loss(net(train_x[idx]), {k: v[idx] for k, v in train_y.items()})
            optimiser.zero_grad()
            value.backward()
            optimiser.step()
            running += float(value.detach()) * len(idx)
        history["train"].append(running / len(train_x))
        history["validation"].append(evaluate(net, val_x, val_y, config.batch_size))
        if history["validation"][-1] < best:
            best = history["validation"][-1]
            torch.save({"state_dict": net.state_dict(), **meta, "epoch": epoch, "history": history}, out)
        if progress:
            progress(epoch, history["train"][-1], history["validation"][-1])
    plot_losses(history, out.with_suffix(".png"), "100 Huber(d̄) + 100 MSE(position) + 10 MSE(6D)")
    (out.with_suffix(".json")).write_text(json.dumps({**meta, "history": history, "best_validation": best}, indent=2))
    return history


def load(checkpoint: Path) -> tuple[FieldNet, dict]:
    """The trained network and the checkpoint's contents; ConfigError when it is not one."""
    try:
        data = torch.load(checkpoint, weights_only=True)
        net = FieldNet(FieldNetConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["net"].items()}))
        net.load_state_dict(data["state_dict"])
    except (OSError, EOFError, RuntimeError, ValueError, KeyError, TypeError, pickle.UnpicklingError) as e:
        raise ConfigError(f"{checkpoint}: not a field-network checkpoint ({e})") from e
    return net.eval(), data
