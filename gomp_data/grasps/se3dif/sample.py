"""Sampling grasps by annealed Langevin dynamics on SE(3).

Grasps start at uniform random rotations and translations ~ N(0, σ_max²) around the cloud's
centre (normalised units). Over `sampling_steps` noise levels σ_k, geometric from σ_max to
σ_min, each step moves every grasp by δ = α_k s + √α_k ξ in its tangent space, with
α_k = σ_k² − σ_{k+1}² (the reverse step of the variance-exploding diffusion the energy was
trained on) and s the score −∂E/∂δ; a last noise-free step δ = σ_min² s removes the remaining
noise (Tweedie). Gradient evaluations per grasp: `sampling_steps` + 1, times `oversample`.

With `oversample` k > 1 the k·n drawn grasps are ranked and n kept: first those whose open hand
is clear of the object, then by energy at σ_min, or by a discriminator's score when one is given
(`discriminator`: trained on the sampler's failures as well as its successes). The energy alone
ranks collisions poorly (it never saw a colliding grasp in training), and a grasp that collides
is a failure whatever its energy. Clear means clear of the object's hulls by the annotator's own
FCL test where the caller knows them (the build does), else clear of its cloud. Where fewer than
`choice`·n of the draws are clear (a configuration's setting, 2 by default), more are drawn (as
many as the clear share so far says are needed, k·n at most a round), up to `max_oversample`·n in
all: on shapes unlike the training set most draws can collide (a thin-walled bin: 7 in 8), and the
ranking needs clear draws to choose among (BENCHMARKS.md, issue 20); objects with enough of them
cost no more.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import torch

from gomp_data.errors import ConfigError
from gomp_data.grasps.se3dif.data import normalised_cloud
from gomp_data.grasps.se3dif.discriminator import GraspDiscriminator, scores
from gomp_data.grasps.se3dif.lie import perturb, random_rotations
from gomp_data.grasps.se3dif.model import GraspDiffusionField, Shape
from gomp_data.gripper import collision_boxes


def noise_levels(net: GraspDiffusionField) -> torch.Tensor:
    c = net.config
    return torch.logspace(np.log10(c.sigma_max), np.log10(c.sigma_min), c.sampling_steps + 1)


@torch.no_grad()
def sample_grasps(net: GraspDiffusionField, cloud: np.ndarray, n: int, seed: int = 0, batch: int = 512,
                  discriminator: GraspDiscriminator | None = None,
                  collides: Callable[[np.ndarray], np.ndarray] | None = None, max_oversample: int | None = None) -> np.ndarray:
    """(n, 4, 4) grasps (object frame, float64) for an object given by its oriented surface
    cloud (N, 6): points (m) and outward normals, as `data.surface_cloud` gives. With the
    configuration's `oversample` k > 1, k·n grasps are drawn (`max_oversample`·n if fewer), more
    while fewer than `choice`·n are clear, up to `max_oversample`·n in all (by default k·n), and the
    best n returned: the clear ones first, then by energy at σ_min or by `discriminator`'s score
    (see the module docstring). `collides` maps grasps (G, 4, 4) to bool (G,); by default, the
    open hand holds a cloud point. A configuration with k = 1 returns its n draws unranked."""
    k = net.config.oversample
    if discriminator is not None and k < 2:
        raise ConfigError("a discriminator ranks oversampled grasps, and this sampler draws one per grasp (oversample 1)")
    shape, centre = encoded(net, cloud, seed)
    generator = torch.Generator().manual_seed(seed)
    if k == 1:
        return _langevin(net, shape, centre, n, generator, batch)
    collides = collides or (lambda T: hand_holds_points(T, cloud[:, :3]))
    drawn, hit = np.zeros((0, 4, 4)), np.zeros(0, dtype=bool)
    limit = (max_oversample or k) * n
    wanted = math.ceil(net.config.choice * n - 1e-9)  # clear draws to choose among (2.2·25 is 55, not 55.000…01)
    while len(drawn) < limit and (clear := np.count_nonzero(~hit)) < wanted:
        more = _langevin(net, shape, centre, _round_size(len(drawn), clear, n, k, limit, wanted), generator, batch)
        drawn, hit = np.concatenate([drawn, more]), np.concatenate([hit, np.asarray(collides(more), dtype=bool)])
    return _ranked(net, shape, centre, cloud, drawn, hit, n, discriminator, seed)


def _round_size(drawn: int, clear: int, n: int, k: int, limit: int, wanted: int) -> int:
    """Draws in the next round: k·n first, then as many as the clear share so far says will
    reach `wanted` clear (n at least, k·n at most), within `limit` in all."""
    if not drawn:
        return min(k * n, limit)  # the first round
    more = math.ceil((wanted - clear) * drawn / clear) if clear else k * n
    return min(max(more, n), k * n, limit - drawn)


def _langevin(net: GraspDiffusionField, shape: Shape, centre: np.ndarray, n: int, generator: torch.Generator,
              batch: int) -> np.ndarray:
    c = net.config
    out = []
    for start in range(0, n, batch):
        m = min(batch, n - start)
        R = random_rotations(m, generator)[None]
        t = c.sigma_max * torch.randn(1, m, 3, generator=generator)
        out.append(_poses(*_anneal(net, shape, R, t, noise_levels(net), generator), centre, c.scale))
    return np.concatenate(out) if out else np.zeros((0, 4, 4))


def _anneal(net: GraspDiffusionField, shape: Shape, R: torch.Tensor, t: torch.Tensor, sigmas: torch.Tensor,
            generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Grasps R (1, m, 3, 3), t (1, m, 3) (normalised units) taken down the noise levels `sigmas`
    by Langevin steps, then the noise-free step at the last level."""
    m = R.shape[1]
    for k in range(len(sigmas) - 1):
        alpha = sigmas[k] ** 2 - sigmas[k + 1] ** 2
        s = net.score(R, t, torch.full((1, m), float(sigmas[k])), shape)
        R, t = perturb(R, t, alpha * s + alpha.sqrt() * torch.randn(1, m, 6, generator=generator))
    s = net.score(R, t, torch.full((1, m), float(sigmas[-1])), shape)
    return perturb(R, t, sigmas[-1] ** 2 * s)


@torch.no_grad()
def refine_grasps(net: GraspDiffusionField, shape: Shape, centre: np.ndarray, near: np.ndarray, n: int, sigma: float,
                  seed: int = 0) -> np.ndarray:
    """(n, 4, 4) grasps drawn near a grasp `near` (4, 4), in the frame of the encoded cloud
    (`encoded`): `near` perturbed by noise of level `sigma` (normalised units; 8 a metre for the
    compact sampler) and taken down the noise levels below it, as the sampler's reverse diffusion
    takes a draw from the σ_max noise down. A partial reverse diffusion, as image editing starts
    one from a noised picture: the draws keep what `near` gets right at scales above `sigma`."""
    c = net.config
    generator = torch.Generator().manual_seed(seed)
    levels = noise_levels(net)
    sigmas = torch.cat([torch.tensor([float(sigma)]), levels[levels < sigma]])
    R = torch.as_tensor(near[:3, :3], dtype=torch.float32).expand(1, n, 3, 3)
    t = torch.as_tensor(c.scale * (near[:3, 3] - centre), dtype=torch.float32).expand(1, n, 3)
    R, t = perturb(R, t, sigma * torch.randn(1, n, 6, generator=generator))
    return _poses(*_anneal(net, shape, R, t, sigmas, generator), centre, c.scale)


def encoded(net: GraspDiffusionField, cloud: np.ndarray, seed: int):
    """The encoded object and the centre its grasps are normalised about."""
    c = net.config
    rng = np.random.default_rng(seed)
    points = cloud[rng.choice(len(cloud), size=c.cloud_points, replace=len(cloud) < c.cloud_points)]
    centre = cloud[:, :3].mean(axis=0)
    return net.encode(torch.as_tensor(normalised_cloud(points, centre, c.scale), dtype=torch.float32)[None]), centre


def _ranked(net: GraspDiffusionField, shape: Shape, centre: np.ndarray, cloud: np.ndarray, grasps: np.ndarray,
            collides: np.ndarray, n: int, discriminator: GraspDiscriminator | None, seed: int) -> np.ndarray:
    """The n best of `grasps`: clear (not `collides`) before colliding, then lowest energy (or
    highest discriminator score) first; only the clear ones are scored when there are n of them."""
    scored = np.flatnonzero(~collides) if np.count_nonzero(~collides) >= n else np.arange(len(grasps))
    T = grasps[scored]
    cost = -scores(discriminator, cloud, T, seed) if discriminator is not None else energies(net, shape, centre, T)
    return grasps[np.sort(scored[np.lexsort((cost, collides[scored]))[:n]])]


@torch.no_grad()
def energies(net: GraspDiffusionField, shape: Shape, centre: np.ndarray, grasps: np.ndarray, chunk: int = 1024) -> np.ndarray:
    """(G,) energies at σ_min of grasps (object frame) on an encoded object (`encoded`), `chunk`
    grasps at a time (a decoder layer holds chunk × 30 points × its width floats: 31 MB)."""
    c = net.config
    out = []
    for start in range(0, len(grasps), chunk):
        part = grasps[start:start + chunk]
        R = torch.as_tensor(part[:, :3, :3], dtype=torch.float32)[None]
        t = torch.as_tensor(c.scale * (part[:, :3, 3] - centre), dtype=torch.float32)[None]
        out.append(net.energy(R, t, torch.full((1, len(part)), c.sigma_min), shape)[0].numpy())
    return np.concatenate(out) if out else np.zeros(0, dtype=np.float32)


def hand_holds_points(grasps: np.ndarray, points: np.ndarray, chunk: int = 512) -> np.ndarray:
    """(G,) whether any of `points` (object frame) lies inside the open hand's collision boxes
    at each grasp: a collision test against the cloud, for objects known only by their cloud.
    On the YCB candidates it agrees with the annotator's FCL test for 99.1–99.6% of them (it
    misses the hulls' slight excess over the surface, and never flags a clear grasp)."""
    P = torch.as_tensor(points, dtype=torch.float32)
    boxes = [(torch.tensor(b.centre), torch.tensor(b.size) / 2) for b in collision_boxes()]
    held = []
    for start in range(0, len(grasps), chunk):  # chunk × 4,096 points × 3 floats: 25 MB
        T = torch.as_tensor(grasps[start:start + chunk], dtype=torch.float32)
        local = (P[None] - T[:, None, :3, 3]) @ T[:, :3, :3]  # Rᵀ(p − t), row vectors
        held.append(torch.stack([((local - c).abs() <= h).all(-1).any(-1) for c, h in boxes]).any(0))
    return torch.cat(held).numpy() if held else np.zeros(0, dtype=bool)


def _orthonormal(R: torch.Tensor) -> torch.Tensor:
    """Project onto SO(3): products of float32 rotations drift off it over many steps."""
    U, _, Vh = torch.linalg.svd(R)
    d = torch.sign(torch.linalg.det(U @ Vh))
    return U @ torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], -1)) @ Vh


def _poses(R: torch.Tensor, t: torch.Tensor, centre: np.ndarray, scale: float) -> np.ndarray:
    """(m, 4, 4) grasps in the cloud's frame (float64, metres) from R (1, m, 3, 3), t (1, m, 3)
    in normalised units."""
    T = np.tile(np.eye(4), (R.shape[1], 1, 1))
    T[:, :3, :3] = _orthonormal(R)[0].double().numpy()
    T[:, :3, 3] = (t[0] / scale + torch.as_tensor(centre, dtype=torch.float32)).double().numpy()
    return T
