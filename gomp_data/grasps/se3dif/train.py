"""Training the grasp energy by denoising score matching on SE(3), with the distance-field loss.

Each step takes a few objects, and for each a random subset of its oriented cloud, of its successful
grasps and of its signed-distance samples, all turned by one random rotation (the encoder's
augmentation, see `model`). Every grasp gets its own noise level σ, log-uniform in [σ_min,
σ_max], and noise ε ~ N(0, I₆): H̃ = (R Exp(σ εω), t + σ εt). The score −∂E/∂δ at H̃ should be
−ε/σ, the score of that Gaussian; the loss is ‖σ s + ε‖² (the σ²-weighted DSM of SE(3)-DiF),
plus `sdf_weight` × the L1 error of the predicted signed distance.

The learning rate is constant, then falls along a cosine over the last `decay_fraction` of the
steps; the weights that are validated, saved and sampled are an exponential moving average of the
trained ones (`ema_decay`), the usual remedy for the noisy last iterates of score matching.

The checkpoint holds the averaged weights (`state_dict`, what sampling loads), the trained ones
and the optimiser (what a resumed run continues from), both configurations, the split, the hashes of
every object's mesh and labels, and the loss history; training resumes from it.
"""

from __future__ import annotations

import copy
import math
import time
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from gomp_data.errors import ConfigError
from gomp_data.grasps.se3dif.checkpoints import load_checkpoint
from gomp_data.grasps.se3dif.data import ObjectData, annotated_objects, load_object, normalised_cloud
from gomp_data.grasps.se3dif.lie import perturb, random_rotations
from gomp_data.grasps.se3dif.model import CONFIGS, GraspDiffusionField, SamplerConfig
from gomp_data.plots import plot_losses
from gomp_data.splits import read_split


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 6000
    objects_per_step: int = 8
    grasps_per_object: int = 32
    sdf_points: int = 256
    learning_rate: float = 1e-3
    final_learning_rate: float = 1e-5
    decay_fraction: float = 0.3
    """The learning rate falls from `learning_rate` to `final_learning_rate` over this last part of
    `steps`; a resumed run with more steps recomputes it for its own total."""
    ema_decay: float = 0.999
    sdf_weight: float = 1.0
    validate_every: int = 200
    min_successes: int = 20
    """Objects with fewer successful grasps are left out of training and validation."""
    seed: int = 0


def object_rng(seed: int, object_id: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(object_id.encode())])


def normalised(data: ObjectData, scale: float) -> dict[str, torch.Tensor]:
    """The object's arrays in the model's units: centred on the cloud's mean, scaled."""
    centre = data.cloud[:, :3].mean(axis=0)
    f = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    return {"cloud": f(normalised_cloud(data.cloud, centre, scale)), "R": f(data.grasps[:, :3, :3]), "t": f(scale * (data.grasps[:, :3, 3] - centre)),
            "sdf_points": f(scale * (data.sdf_points - centre)), "sdf": f(scale * data.sdf)}


def make_batch(objects: list[dict[str, torch.Tensor]], config: TrainConfig, model: SamplerConfig,
               generator: torch.Generator) -> dict[str, torch.Tensor]:
    """One step's objects, each with its subsets, turned by a random rotation per object."""
    pick = torch.randint(len(objects), (config.objects_per_step,), generator=generator)
    Q = random_rotations(len(pick), generator)
    parts: dict[str, list[torch.Tensor]] = {k: [] for k in ("cloud", "R", "t", "sdf_points", "sdf")}
    for q, i in zip(Q, pick.tolist()):
        o = objects[i]
        sub = lambda n, k: torch.randint(len(o[k]), (n,), generator=generator)  # noqa: E731
        g, s = sub(config.grasps_per_object, "R"), sub(config.sdf_points, "sdf")
        parts["cloud"].append((o["cloud"][sub(model.cloud_points, "cloud")].reshape(-1, 2, 3) @ q.T).reshape(-1, 6))
        parts["R"].append(q @ o["R"][g])
        parts["t"].append(o["t"][g] @ q.T)
        parts["sdf_points"].append(o["sdf_points"][s] @ q.T)
        parts["sdf"].append(o["sdf"][s])
    return {k: torch.stack(v) for k, v in parts.items()}


def losses(net: GraspDiffusionField, batch: dict[str, torch.Tensor], generator: torch.Generator,
           create_graph: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """(DSM, SDF) losses of a batch."""
    c = net.config
    B, G = batch["t"].shape[:2]
    sigma = torch.exp(torch.empty(B, G).uniform_(math.log(c.sigma_min), math.log(c.sigma_max), generator=generator))
    eps = torch.randn(B, G, 6, generator=generator)
    R, t = perturb(batch["R"], batch["t"], sigma[..., None] * eps)
    shape = net.encode(batch["cloud"])
    score = net.score(R, t, sigma, shape, create_graph=create_graph)
    dsm = ((sigma[..., None] * score + eps) ** 2).sum(-1).mean()
    sdf = (net.sdf(batch["sdf_points"], shape) - batch["sdf"]).abs().mean()
    return dsm, sdf


def validation_loss(net: GraspDiffusionField, batches: list[dict[str, torch.Tensor]], seed: int) -> float:
    """DSM loss on fixed held-out batches with fixed noise, so successive values compare."""
    generator = torch.Generator().manual_seed(seed)
    total = 0.0
    for batch in batches:
        dsm, _ = losses(net, batch, generator, create_graph=False)
        total += float(dsm)
    return total / len(batches)


def learning_rate(step: int, config: TrainConfig) -> float:
    """Constant, then a cosine down to `final_learning_rate` at `config.steps`."""
    start = config.steps * (1.0 - config.decay_fraction)
    if step <= start:
        return config.learning_rate
    progress = (step - start) / (config.steps - start)
    low, high = config.final_learning_rate, config.learning_rate
    return low + 0.5 * (high - low) * (1.0 + math.cos(math.pi * progress))


@torch.no_grad()
def update_average(average: GraspDiffusionField, net: GraspDiffusionField, step: int, decay: float) -> None:
    """One step of the moving average; its decay grows from 0.1 so that a short run's average
    is not dominated by the initial weights."""
    weight = 1.0 - min(decay, (1.0 + step) / (10.0 + step))
    for a, p in zip(average.parameters(), net.parameters()):
        a.lerp_(p, weight)


def load(checkpoint: Path) -> tuple[GraspDiffusionField, dict]:
    """The trained network and the checkpoint's contents; ConfigError when it is not one."""
    return load_checkpoint(checkpoint, lambda model: GraspDiffusionField(SamplerConfig.from_dict(model)), "sampler")


def train(build: Path, out: Path, config: TrainConfig = TrainConfig(), model: SamplerConfig = CONFIGS["compact"],
          resume: bool = False, progress: Callable[[int, float, float | None], None] | None = None) -> dict:
    """Train on the annotated objects of `build`'s training split, validate on those of its
    validation split (resuming from `out` when asked); writes the checkpoint at every validation
    and the loss plot beside it. Returns the history."""
    ids = annotated_objects(build, config.min_successes)
    recorded = read_split(build)
    training = [i for i in recorded.training if i in ids]
    validation = [i for i in recorded.validation if i in ids]
    if not training or not validation:
        raise ConfigError(f"{build}: {len(training)} training and {len(validation)} validation objects with "
                          f"≥ {config.min_successes} successful grasps from the analytic annotator; need one or more of each")
    ids = training + validation
    data = {i: load_object(build, i, object_rng(config.seed, i)) for i in ids}
    objects = {i: normalised(data[i], model.scale) for i in ids}
    torch.manual_seed(config.seed)
    net = GraspDiffusionField(model)
    average = copy.deepcopy(net).requires_grad_(False)
    optimiser = torch.optim.Adam(net.parameters(), lr=config.learning_rate)
    history: dict = {"step": [], "train": [], "validation": [], "seconds": []}
    meta = {"build": str(Path(build).resolve()), "model": model.to_dict(), "train": asdict(config), "split": recorded.to_dict(),
            "training_objects": training, "validation_objects": validation, "data": {i: data[i].hashes for i in ids}}
    start = 0
    if resume and Path(out).is_file():
        state = torch.load(out, weights_only=True)
        try:
            trained = SamplerConfig.from_dict(state["model"]).architecture()
        except (TypeError, ValueError) as e:  # a key this version does not know, or a value it refuses
            raise ConfigError(f"{out}: its model configuration cannot be read ({e}); cannot resume from it") from e
        if state["data"] != meta["data"] or trained != model.architecture():
            raise ConfigError(f"{out}: trained on other data or another model configuration; cannot resume from it")
        average.load_state_dict(state["state_dict"])
        net.load_state_dict(state.get("trained_state_dict", state["state_dict"]))
        optimiser.load_state_dict(state["optimiser"])
        history, start = state["history"], state["step"]
    generator = torch.Generator().manual_seed(config.seed * 1_000_003 + start)
    val_generator = torch.Generator().manual_seed(config.seed + 1)
    held = [make_batch([objects[i] for i in validation], config, model, val_generator) for _ in range(4)]
    train_list = [objects[i] for i in training]
    running, count, clock = 0.0, 0, time.perf_counter()
    for step in range(start + 1, config.steps + 1):
        for group in optimiser.param_groups:
            group["lr"] = learning_rate(step, config)
        dsm, sdf = losses(net, make_batch(train_list, config, model, generator), generator)
        optimiser.zero_grad()
        (dsm + config.sdf_weight * sdf).backward()
        optimiser.step()
        update_average(average, net, step, config.ema_decay)
        running, count = running + float(dsm.detach()), count + 1
        validated = None
        if step % config.validate_every == 0 or step == config.steps:
            validated = validation_loss(average, held, config.seed + 2)
            elapsed = (history["seconds"][-1] if history["seconds"] else 0.0) + time.perf_counter() - clock
            history["step"].append(step)
            history["train"].append(running / count)
            history["validation"].append(validated)
            history["seconds"].append(elapsed)
            running, count, clock = 0.0, 0, time.perf_counter()
            torch.save({"state_dict": average.state_dict(), "trained_state_dict": net.state_dict(),
                        "optimiser": optimiser.state_dict(), **meta, "step": step, "history": history}, out)
            plot_losses({"train": history["train"], "validation (held-out objects)": history["validation"]},
                        Path(out).with_suffix(".png"), "SE(3) denoising score matching, ‖σ s + ε‖²", "step", history["step"])
        if progress:
            progress(step, float(dsm.detach()), validated)
    return history
