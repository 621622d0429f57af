"""A grasp discriminator trained on the sampler's own samples (GraspGen's on-generator idea).

The energy ranks the oversampled grasps poorly where it is least sure, on shapes unlike its
training set, and it never saw a failed grasp. The discriminator is told what failed: it scores
a grasp from the part of the object's cloud inside the open hand's reach, in the gripper frame
(points and normals), so it reads local geometry (what the fingers would close on) rather than
the object's identity, which is what should carry over to new shapes. A PointNet with ReLU
features, max-pooled over the points in the crop (points outside it are masked to zero; an empty
crop gives a zero vector and the crop's fill as its only evidence), then an MLP to a logit.

Training examples are the samples of a build whose grasps came from the sampler (`--grasp-sampler
se3dif`), labelled by the annotator (FCL against the hulls, then the trial). The ranking it
serves comes after a collision check (`sample._ranked`: the cloud's, or the hulls' in a build),
so its examples are the samples the cloud check passes, a hull collision it misses counting as
a failure. They should be the sampler's raw draws, what the ranking sees: a build's samples are
what the energy kept, and a discriminator trained on those alone never saw the draws the energy
turns away. A build from a copy of the sampler checkpoint with `oversample` 1 keeps every draw
(runs/sampler-family/). Objects and
sides come from the build's split; batches take successes and failures in equal numbers; a
half turn about the approach axis (the same grasp: the fingers are alike) augments them.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import trimesh
from scipy.stats import rankdata
from torch import nn

from gomp_data.errors import ConfigError
from gomp_data.files import sha256_file
from gomp_data.grasps.artifacts import load_grasps, load_summary
from gomp_data.grasps.se3dif.checkpoints import load_checkpoint
from gomp_data.grasps.se3dif.data import label_hashes, surface_cloud
from gomp_data.grasps.se3dif.train import object_rng
from gomp_data.gripper import FINGER_SIZE, FINGER_Z, HAND_SIZE, HAND_Z, MAX_OPENING, TCP_Z
from gomp_data.plots import plot_losses
from gomp_data.splits import read_split

CROP_LOW = np.array([-(MAX_OPENING / 2 + FINGER_SIZE[0] + 0.01), -(HAND_SIZE[1] / 2 + 0.01), HAND_Z[0]])
CROP_HIGH = np.array([MAX_OPENING / 2 + FINGER_SIZE[0] + 0.01, HAND_SIZE[1] / 2 + 0.01, FINGER_Z[1] + 0.02])
"""The crop in the gripper frame: the hand's boxes grown by 1 cm sideways and 2 cm past the
fingertips, from the palm's back on (what the hand touches or closes on)."""
SCALE = 20.0
"""Crop coordinates per metre, about the TCP: the crop spans about ±1."""


@dataclass(frozen=True)
class DiscriminatorConfig:
    crop_points: int = 128
    """Cloud points read per grasp (a random subset of those in the crop; fewer are masked)."""
    widths: tuple[int, ...] = (64, 128, 128)
    head: tuple[int, ...] = (128, 64)

    @classmethod
    def from_dict(cls, d: dict) -> "DiscriminatorConfig":
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


@dataclass(frozen=True)
class DiscriminatorTraining:
    steps: int = 3000
    objects_per_step: int = 16
    grasps_per_object: int = 16
    """Half successes, half failures (drawn with replacement where an object has few)."""
    examples_per_object: int = 800
    """Labelled samples kept per object, cropped once: up to half of them failures (the rarer
    label), successes for the rest."""
    min_each: int = 5
    """Objects with fewer successes or failures (a collision counting as one) are left out."""
    learning_rate: float = 1e-3
    validate_every: int = 250
    seed: int = 0


class GraspDiscriminator(nn.Module):
    def __init__(self, config: DiscriminatorConfig = DiscriminatorConfig()) -> None:
        super().__init__()
        self.config = config
        layers: list[nn.Module] = []
        for a, b in zip((6, *config.widths[:-1]), config.widths):
            layers += [nn.Linear(a, b), nn.ReLU()]
        self.points = nn.Sequential(*layers)
        sizes = (config.widths[-1] + 1, *config.head)
        head: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            head += [nn.Linear(a, b), nn.ReLU()]
        self.head = nn.Sequential(*head, nn.Linear(sizes[-1], 1))

    def forward(self, crops: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(G, K, 6) crops and their (G, K) masks → (G,) logits of success."""
        features = (self.points(crops) * mask[..., None]).amax(dim=1)
        fill = mask.float().mean(dim=1, keepdim=True)
        return self.head(torch.cat([features, fill], dim=-1)).squeeze(-1)


def crops(cloud: np.ndarray, grasps: np.ndarray, k: int, generator: torch.Generator, chunk: int = 512) -> tuple[torch.Tensor, torch.Tensor]:
    """(G, k, 6) points (about the TCP, scaled) and normals in each grasp's frame, of a random
    subset of the cloud's points inside the crop, and their (G, k) mask."""
    P = torch.as_tensor(cloud[:, :3], dtype=torch.float32)
    N = torch.as_tensor(cloud[:, 3:], dtype=torch.float32)
    low, high = torch.as_tensor(CROP_LOW, dtype=torch.float32), torch.as_tensor(CROP_HIGH, dtype=torch.float32)
    tcp = torch.tensor([0.0, 0.0, TCP_Z])
    out, masks = [], []
    for start in range(0, len(grasps), chunk):
        T = torch.as_tensor(grasps[start:start + chunk], dtype=torch.float32)
        R = T[:, :3, :3]
        local = (P[None] - T[:, None, :3, 3]) @ R  # Rᵀ(p − t), row vectors
        inside = ((local >= low) & (local <= high)).all(-1)
        key = inside.float() + torch.rand(inside.shape, generator=generator)  # inside first, at random
        pick = key.topk(k, dim=1).indices
        chosen = torch.gather(local, 1, pick[..., None].expand(-1, -1, 3))
        normals = N[pick] @ R
        masks.append(torch.gather(inside, 1, pick))
        out.append(torch.cat([SCALE * (chosen - tcp), normals], -1))
    if not out:
        return torch.zeros(0, k, 6), torch.zeros(0, k, dtype=torch.bool)
    return torch.cat(out), torch.cat(masks)


@torch.no_grad()
def scores(net: GraspDiscriminator, cloud: np.ndarray, grasps: np.ndarray, seed: int = 0, chunk: int = 1024) -> np.ndarray:
    """(G,) logits of success for grasps (object frame) on an object given by its oriented cloud,
    `chunk` grasps at a time (the widest layer holds chunk × crop_points × 128 floats: 64 MB)."""
    generator = torch.Generator().manual_seed(seed)
    c, m = crops(cloud, grasps, net.config.crop_points, generator)
    return np.concatenate([net(c[i:i + chunk], m[i:i + chunk]).numpy() for i in range(0, len(c), chunk)] or [np.zeros(0)])


def auc(logits: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve (the chance that a success outranks a failure), by ranks."""
    labels = np.asarray(labels, dtype=bool)
    positives, negatives = labels.sum(), (~labels).sum()
    if not positives or not negatives:
        return float("nan")
    ranks = rankdata(logits)
    return float((ranks[labels].sum() - positives * (positives + 1) / 2) / (positives * negatives))


@dataclass
class Examples:
    """One object's cropped, labelled samples."""

    object_id: str
    crops: torch.Tensor
    mask: torch.Tensor
    success: torch.Tensor


def labelled_objects(build: Path, min_each: int) -> list[str]:
    """Objects whose grasps the sampler proposed and the annotator labelled, with at least
    `min_each` successes and as many failures."""
    ids = []
    for folder in sorted(Path(build).glob("objects/*/grasps")):
        if load_summary(folder).sampler != "se3dif":
            continue
        success = load_grasps(folder)["success"]
        if success.sum() >= min_each and (~success).sum() >= min_each:
            ids.append(folder.parent.name)
    return ids


def examples(object_id: str, cloud: np.ndarray, grasps: np.ndarray, success: np.ndarray, config: DiscriminatorConfig,
             seed: int) -> Examples:
    """Labelled grasps of one object (its oriented cloud, object frame), cropped once."""
    c, m = crops(cloud, grasps, config.crop_points, torch.Generator().manual_seed(seed))
    return Examples(object_id, c, m, torch.as_tensor(success, dtype=torch.bool))


def object_examples(build: Path, object_id: str, config: DiscriminatorConfig, training: DiscriminatorTraining) -> tuple[Examples, dict]:
    """The object's samples that the ranking sees (clear of the cloud, from a surface cloud drawn
    as the sampler draws one; a hull collision the cloud misses is a failure), up to
    `examples_per_object` of them with up to half failures, cropped; and the hashes of what was read."""
    from gomp_data.grasps.se3dif.sample import hand_holds_points  # sample ranks with this module

    folder = Path(build) / "objects" / object_id
    mesh = trimesh.load(folder / "assets" / "mesh.obj", force="mesh", process=False)
    labels = load_grasps(folder / "grasps")
    rng = object_rng(training.seed, object_id)
    cloud = surface_cloud(mesh, rng)
    clear = np.flatnonzero(~hand_holds_points(labels["T_obj_grasp"], cloud[:, :3]))
    shuffled = rng.permutation(clear)
    failures = shuffled[~labels["success"][shuffled]][: training.examples_per_object // 2]
    order = np.concatenate([failures, shuffled[labels["success"][shuffled]][: training.examples_per_object - len(failures)]])
    ex = examples(object_id, cloud, labels["T_obj_grasp"][order], labels["success"][order], config, training.seed)
    return ex, label_hashes(folder)


HALF_TURN = torch.tensor([-1.0, -1.0, 1.0, -1.0, -1.0, 1.0])
"""A half turn about the approach axis, on (point, normal) rows: x and y change sign."""


def _batch(objects: list[Examples], training: DiscriminatorTraining, generator: torch.Generator):
    half = training.grasps_per_object // 2
    picked = torch.randint(len(objects), (training.objects_per_step,), generator=generator).tolist()
    rows = []
    for i in picked:
        o = objects[i]
        for label in (True, False):
            pool = torch.nonzero(o.success == label).squeeze(1)
            rows.append((o, pool[torch.randint(len(pool), (half,), generator=generator)], label))
    c = torch.cat([o.crops[j] for o, j, _ in rows])
    m = torch.cat([o.mask[j] for o, j, _ in rows])
    y = torch.cat([torch.full((len(j),), float(label)) for _, j, label in rows])
    turned = torch.rand(len(c), generator=generator) < 0.5
    c = torch.where(turned[:, None, None], c * HALF_TURN, c)
    return c, m, y


@torch.no_grad()
def validation_auc(net: GraspDiscriminator, objects: list[Examples]) -> float:
    """The mean over objects of the AUC within each object (ranking is within an object)."""
    return float(np.nanmean([auc(net(o.crops, o.mask).numpy(), o.success.numpy()) for o in objects]))


def load_discriminator(path: Path) -> tuple[GraspDiscriminator, dict]:
    """The trained discriminator and its checkpoint's contents; ConfigError when it is not one."""
    return load_checkpoint(path, lambda model: GraspDiscriminator(DiscriminatorConfig.from_dict(model)), "discriminator")


def discriminator_params(path: str | Path, check: bool = True) -> dict:
    """The grasps stage's parameters naming a discriminator: its absolute path and sha256 (part of
    the cache key). With `check`, ConfigError naming the file when it is not a discriminator."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"grasp discriminator {path}: no such file")
    if check:
        load_discriminator(path)
    return {"discriminator": str(path.resolve()), "discriminator_sha256": sha256_file(path)}


def train_discriminator(build: Path, out: Path, training: DiscriminatorTraining = DiscriminatorTraining(),
                        config: DiscriminatorConfig = DiscriminatorConfig(), resume: bool = False,
                        progress: Callable[[int, float, float | None], None] | None = None) -> dict:
    """Train on the labelled samples of `build`'s training split and validate on its validation
    split (`fit`); the checkpoint records the build, split, sampler checkpoints and data hashes."""
    ids = labelled_objects(build, training.min_each)
    split = read_split(build)
    loaded = {i: object_examples(build, i, config, training) for i in split.side("training") + split.side("validation") if i in ids}
    loaded = {i: v for i, v in loaded.items() if v[0].success.any() and not v[0].success.all()}  # both, clear of the cloud
    sides = {s: [i for i in split.side(s) if i in loaded] for s in ("training", "validation")}
    if not sides["training"] or not sides["validation"]:
        raise ConfigError(f"{build}: {len(sides['training'])} training and {len(sides['validation'])} validation objects whose "
                          f"sampler samples have ≥ {training.min_each} successes and failures (and both clear of the cloud); "
                          "need one or more of each (build with --grasp-sampler se3dif)")
    checkpoints = {load_summary(Path(build) / "objects" / i / "grasps").checkpoint_sha256 for i in loaded}
    meta = {"build": str(Path(build).resolve()), "split": split.to_dict(), "sampler_checkpoints": sorted(checkpoints),
            "data": {i: h for i, (_, h) in loaded.items()}}
    return fit([loaded[i][0] for i in sides["training"]], [loaded[i][0] for i in sides["validation"]], out, training,
               config, meta, resume, progress)


def fit(train_set: list[Examples], validation_set: list[Examples], out: Path, training: DiscriminatorTraining = DiscriminatorTraining(),
        config: DiscriminatorConfig = DiscriminatorConfig(), meta: dict | None = None, resume: bool = False,
        progress: Callable[[int, float, float | None], None] | None = None) -> dict:
    """Binary cross-entropy on balanced batches of `train_set`, the AUC on `validation_set` every
    `validate_every` steps; saves the best-validated weights to `out` with `meta`, the
    history and the optimiser (resumable when `meta` is the same), and the curve beside it."""
    one_sided = [e.object_id for e in train_set if e.success.all() or not e.success.any()]
    if one_sided or not train_set or not validation_set:
        raise ConfigError(f"discriminator training needs successes and failures of every training object (not of "
                          f"{', '.join(one_sided) or 'none'}) and a validation object")
    meta = {**(meta or {}), "model": asdict(config), "train": asdict(training),
            "training_objects": [e.object_id for e in train_set], "validation_objects": [e.object_id for e in validation_set]}
    torch.manual_seed(training.seed)
    net = GraspDiscriminator(config)
    optimiser = torch.optim.Adam(net.parameters(), lr=training.learning_rate)
    history: dict = {"step": [], "train": [], "validation_auc": [], "seconds": []}
    start, best, best_state = 0, -1.0, copy.deepcopy(net.state_dict())
    if resume and Path(out).is_file():
        state = torch.load(out, weights_only=True)
        same = lambda m: {k: ({**v, "steps": None} if k == "train" else v) for k, v in m.items()}  # noqa: E731
        if same({k: state.get(k) for k in meta}) != same(meta):
            raise ConfigError(f"{out}: trained on other data or another configuration; cannot resume from it")
        net.load_state_dict(state["trained_state_dict"])
        optimiser.load_state_dict(state["optimiser"])
        history, start = state["history"], state["step"]
        best, best_state = max(history["validation_auc"], default=-1.0), state["state_dict"]
    running, count, clock = 0.0, 0, time.perf_counter()
    for step in range(start + 1, training.steps + 1):
        # Each step's batch from its own seed: a resumed run draws what the uninterrupted one would.
        c, m, y = _batch(train_set, training, torch.Generator().manual_seed(training.seed * 1_000_003 + step))
        loss = nn.functional.binary_cross_entropy_with_logits(net(c, m), y)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        running, count = running + float(loss.detach()), count + 1
        validated = None
        if step % training.validate_every == 0 or step == training.steps:
            validated = validation_auc(net, validation_set)
            history["step"].append(step)
            history["train"].append(running / count)
            history["validation_auc"].append(validated)
            history["seconds"].append((history["seconds"][-1] if history["seconds"] else 0.0) + time.perf_counter() - clock)
            running, count, clock = 0.0, 0, time.perf_counter()
            if validated > best:
                best, best_state = validated, copy.deepcopy(net.state_dict())
            torch.save({"state_dict": best_state, "trained_state_dict": net.state_dict(), "optimiser": optimiser.state_dict(),
                        **meta, "step": step, "history": history}, out)
            plot_losses({"train (BCE)": history["train"], "validation AUC (held-out objects)": history["validation_auc"]},
                        Path(out).with_suffix(".png"), "grasp discriminator", "step", history["step"])
        if progress:
            progress(step, float(loss.detach()), validated)
    return history
