"""The SE(3)-DiffusionFields grasp energy (Urain et al., ICRA 2023), in two sizes.

E(H, σ | cloud): a PointNet encodes the object's cloud into a latent z; a decoder maps a point
x and z to a feature (and, by a linear head, the signed distance at x, the auxiliary task);
the energy network reads the features at 30 fixed gripper points moved by the grasp H,
together with an embedding of the noise level σ. Everything works in normalised coordinates:
centred on the cloud's mean and scaled by `scale`, as the paper's code does.

Where we depart from the paper's decoder, and why: the cloud carries normals, and besides z
the decoder reads x's offsets to its `neighbours` nearest cloud points (sorted by distance),
their components along those points' normals (a signed distance: a finger inside the object
shows at once), and Fourier features of x. With z
alone the network must learn where the surface is from a global code before it can learn
where a finger may go; on a 2-core CPU that did not get below a 6 mm noise level in 1,000 steps
(the score at σ = 0.05 pointed only 0.27 of the way towards the clean grasp, in cosine).

Shape encoder: a PointNet trained with random rotations of object and grasps together, not a
Vector-Neuron PointNet. Our objects come in their own canonical frames and samples are asked
for in that frame, so exact equivariance buys little; the augmentation covers objects given in
other poses, and a plain PointNet is 3× cheaper per point on the CPU this must train on.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import NamedTuple

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import nn

from gomp_data.grasps.se3dif.lie import perturb
from gomp_data.gripper import FINGER_SIZE, FINGER_Z, HAND_SIZE, HAND_Z, MAX_OPENING


def gripper_points() -> np.ndarray:
    """30 points of the open Franka hand in the gripper frame: 10 on each finger (its inner face
    at two widths and four heights, and its outer face), 10 under the palm."""
    inner = MAX_OPENING / 2
    heights = np.linspace(FINGER_Z[0], FINGER_Z[1], 4)
    points = []
    for side in (1.0, -1.0):
        points += [(side * inner, y, z) for z in heights for y in (-FINGER_SIZE[1] / 2, FINGER_SIZE[1] / 2)]
        points += [(side * (inner + FINGER_SIZE[0]), 0.0, z) for z in heights[[0, 3]]]
    points += [(x, y, HAND_Z[1]) for x in np.linspace(-HAND_SIZE[0] / 2, HAND_SIZE[0] / 2, 5) for y in (-0.02, 0.02)]
    return np.asarray(points)


@dataclass(frozen=True)
class SamplerConfig:
    name: str = "compact"
    cloud_points: int = 1024
    """Points of the object cloud the encoder reads."""
    encoder: tuple[int, ...] = (64, 128, 256)
    latent: int = 128
    decoder: tuple[int, ...] = (256, 256)
    feature: int = 16
    """Feature per gripper point (the energy network reads 30 of them)."""
    energy: tuple[int, ...] = (256, 256)
    time_features: int = 16
    scale: float = 8.0
    """Normalised units per metre (the paper's code scales objects by 8)."""
    neighbours: int = 8
    """Nearest cloud points whose offsets the decoder reads at each point."""
    frequencies: int = 6
    """Fourier features of the decoder's points, periods down to 2 / 2^(frequencies-1) units:
    a plain MLP on xyz learns features sharp on the millimetre scale far too slowly."""
    sigma_min: float = 0.02
    sigma_max: float = 1.0
    """Noise levels in normalised units (translation) and radians (rotation)."""
    sampling_steps: int = 10
    """Annealed Langevin steps from sigma_max to sigma_min; one more gradient for the final denoise."""
    oversample: int = 4
    """Grasps sampled per grasp returned, the best ones kept (clear of the cloud, then lowest
    energy: `sample`). For the same cost, 10 steps × 4 doubled the trial success of 40 steps × 1
    (5,000-step checkpoint, energy ranking alone, BENCHMARKS.md)."""
    choice: float = 2.0
    """Clear draws per grasp kept that extra rounds of drawing aim for (`sample`): with as many
    clear draws as grasps kept, the ranking has no choice. Compact, 8 draws a grasp at most, on the
    42 held-out procedural objects: 86.0% trial success at 1.5, 87.9% at 2 (96 and 94 grasps/s);
    more choice costs draws wherever fewer are clear (BENCHMARKS.md, issue 20)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.choice) and self.choice > 0):  # else no round is drawn at all
            raise ValueError(f"choice {self.choice}: expected a positive number of clear draws a grasp")

    def to_dict(self) -> dict:
        return asdict(self)

    def architecture(self) -> dict:
        """The fields training depends on (not how samples are drawn): what a resumed run must match."""
        return {k: v for k, v in self.to_dict().items() if k not in SAMPLING_FIELDS}

    @classmethod
    def from_dict(cls, d: dict) -> "SamplerConfig":
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


SAMPLING_FIELDS = ("sampling_steps", "oversample", "choice")

CONFIGS = {
    "compact": SamplerConfig(),
    "paper": replace(SamplerConfig(), name="paper", encoder=(128, 256, 512), latent=512, decoder=(512, 512, 512), feature=32,
                     energy=(1024, 512, 256), time_features=32, sampling_steps=239, oversample=1),
    "narrow": replace(SamplerConfig(), name="narrow", decoder=(128, 128), sampling_steps=9, choice=2.5),
}
"""compact trains and samples on a 2-core CPU; paper is about SE(3)-DiF's size (2.9M parameters,
240 gradient evaluations per grasp), for a GPU; narrow is compact with its decoder half as wide:
the decoder runs at the 30 gripper points of every grasp and is most of the sampling's cost, so
narrow samples 1.7× as fast on 2 cores at compact's settings (0.57 s against 0.97 s for 100 grasps
from 400 draws). It spends part of that on more choice for the ranking (2.5 clear draws a grasp)
and wins a little back with 9 steps: its best trade of success for speed at ≥ 100 grasps/s on the
held-out sets, 1.4–1.5× compact's speed there (BENCHMARKS.md, issue 20)."""


def mlp(sizes: tuple[int, ...]) -> nn.Sequential:
    """Linear layers with SiLU between them: smooth, so the energy's gradient (the score) is too."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.SiLU())
    return nn.Sequential(*layers)


class Shape(NamedTuple):
    """What the energy knows of an object: its latent and its normalised cloud."""

    latent: torch.Tensor
    cloud: torch.Tensor


class GraspDiffusionField(nn.Module):
    def __init__(self, config: SamplerConfig = SamplerConfig()) -> None:
        super().__init__()
        self.config = config
        c = config
        self.encoder = nn.Sequential(mlp((6, *c.encoder)), nn.SiLU())
        self.to_latent = nn.Linear(c.encoder[-1], c.latent)
        # The decoder's first layer on [x, z] is split so z's part is computed once per object.
        self.point_in = nn.Linear(3 + 6 * c.frequencies + 4 * c.neighbours, c.decoder[0])
        self.latent_in = nn.Linear(c.latent, c.decoder[0], bias=False)
        self.decoder = nn.Sequential(nn.SiLU(), mlp((*c.decoder, c.feature)))
        self.sdf_head = nn.Linear(c.feature, 1)
        self.energy_net = mlp((30 * c.feature + c.time_features, *c.energy, 1))
        self.register_buffer("points", torch.as_tensor(gripper_points() * c.scale, dtype=torch.float32))
        self.register_buffer("time_frequencies", torch.exp(torch.linspace(0.0, math.log(100.0), c.time_features // 2)))
        self.register_buffer("point_frequencies", math.pi * 2.0 ** torch.arange(c.frequencies, dtype=torch.float32))

    def encode(self, cloud: torch.Tensor) -> Shape:
        """(B, P, 6) normalised oriented clouds (points, unit normals) → their shapes."""
        return Shape(self.to_latent(self.encoder(cloud).amax(dim=1)), cloud)

    def features(self, x: torch.Tensor, shape: Shape) -> torch.Tensor:
        """(B, M, 3) normalised points → (B, M, feature)."""
        B, M, _ = x.shape
        P, k = shape.cloud.shape[1], self.config.neighbours
        nearest = _nearest(x.detach(), shape.cloud[..., :3].detach(), k).to(x.device)
        rows = (nearest + P * torch.arange(B, device=x.device)[:, None, None]).reshape(-1)
        neighbours = shape.cloud.reshape(-1, 6)[rows].reshape(B, M, k, 6)
        offsets = x[:, :, None] - neighbours[..., :3]
        signed = (offsets * neighbours[..., 3:]).sum(-1)  # along each neighbour's normal: < 0 inside
        phase = (x[..., None] * self.point_frequencies).flatten(-2)
        encoded = torch.cat([x, torch.sin(phase), torch.cos(phase), offsets.flatten(-2), signed], -1)
        return self.decoder(self.point_in(encoded) + self.latent_in(shape.latent)[:, None])

    def sdf(self, x: torch.Tensor, shape: Shape) -> torch.Tensor:
        """Signed distance (normalised units, positive outside) at (B, M, 3) points."""
        return self.sdf_head(self.features(x, shape)).squeeze(-1)

    def energy(self, R: torch.Tensor, t: torch.Tensor, sigma: torch.Tensor, shape: Shape) -> torch.Tensor:
        """(B, G) energies of grasps R (B, G, 3, 3), t (B, G, 3) at noise levels sigma (B, G).

        The network's output is divided by σ, so the score it must give at σ, of size 1/σ, comes
        from an output of size 1 at every noise level (the usual preconditioning of score models)."""
        B, G = t.shape[:2]
        x = torch.einsum("bgij,pj->bgpi", R, self.points) + t[:, :, None]
        f = self.features(x.reshape(B, G * len(self.points), 3), shape).reshape(B, G, -1)
        phase = torch.log(sigma)[..., None] * self.time_frequencies
        return self.energy_net(torch.cat([f, torch.sin(phase), torch.cos(phase)], -1)).squeeze(-1) / sigma

    def score(self, R: torch.Tensor, t: torch.Tensor, sigma: torch.Tensor, shape: Shape,
              create_graph: bool = False) -> torch.Tensor:
        """−∂E/∂δ at δ = 0 for the perturbation (R Exp(δω), t + δt): (B, G, 6), (δt, δω)."""
        with torch.enable_grad():
            delta = torch.zeros(*t.shape[:2], 6, dtype=t.dtype, device=t.device, requires_grad=True)
            Rp, tp = perturb(R, t, delta)
            energy = self.energy(Rp, tp, sigma, shape)
            (grad,) = torch.autograd.grad(energy.sum(), delta, create_graph=create_graph)
        return -grad


def _nearest(x: torch.Tensor, cloud: torch.Tensor, k: int) -> torch.Tensor:
    """(B, M, k) indices of each point's k nearest cloud points, nearest first: a k-d tree per
    object (cdist and topk took 40% of the sampling time), queried on torch's threads (a build
    worker has one)."""
    x, cloud = x.cpu().double().numpy(), cloud.cpu().double().numpy()
    workers = torch.get_num_threads()
    return torch.from_numpy(np.stack([cKDTree(c).query(q, k, workers=workers)[1] for q, c in zip(x, cloud)]))


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
