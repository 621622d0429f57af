"""Initial states of the teacher's episodes: resting poses where a top-down grasp fails.

The task starts where the robot must first push or tip the object (paper §4.4): random drops
onto the table that came to rest (the library's settling), kept only where the grasp fails.
Which grasp is `InitialParams.approach`: "any", a top-down gripper free to move to the object
fails with every grasp tried (the object's successful grasps whose approach, at that pose,
points most nearly straight down, each turned to vertical and tried in the MuJoCo trial), so
every start lies on a face no grasp works from; or "fixed", the gripper at its fixed approach
pose fails (the paper's real-robot starts, §5.3: "a direct grasp from a fixed approach pose
... fails"), which is the success test's complement: the pose is outside the tolerances of
every reference (`outside`), so a start may also lie on a graspable face, away from where the
fixed gripper reaches it. d̄ is recorded beside each pose. Drawing them costs seconds per object, so they are cached in a
file keyed by the object's assets and the drawing parameters; an episode reset only indexes.
Graspability is decided at the object's own scale; a scaled episode scales the pose's height.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from gomp.field import is_success
from gomp.field.states import WORKSPACE_XY, label
from gomp_data.files import atomic_path, canonical_json, sha256_file
from gomp_data.sim import RegraspParams, Settler, SimObject, TopDownRegrasp


APPROACHES = ("any", "fixed")
"""`InitialParams.approach`'s choices."""


@dataclass(frozen=True)
class InitialParams:
    drops: int = 96
    """Random drops per object; the non-graspable share of them is reported."""
    grasps_tried: int = 16
    """Grasps tried per pose, those approaching most nearly from above."""
    seed: int = 0
    region: float | None = None
    """Half-width (m) of the square around the point under the gripper home where the drops fall;
    None: the field's whole workspace (`WORKSPACE_XY`, ±15 cm), where a start lies a median
    10–12 cm from the references (which sit 2–8 cm from that point)."""
    approach: str = "any"
    """Which grasp a start must defeat (module docstring): one of `APPROACHES`. With "fixed" the
    drawing keeps every resting drop; the environment then leaves out those within a reference's
    tolerances (`outside`), with the references closed under the object's symmetries where the
    environment closes them, as its success test does."""

    def __post_init__(self) -> None:
        if self.approach not in APPROACHES:
            raise ValueError(f"approach={self.approach!r}: choose one of {', '.join(APPROACHES)}")


@dataclass
class InitialStates:
    T_world_obj: np.ndarray
    """(N, 4, 4) resting poses the approach's grasp fails on (with "fixed": every resting drop,
    until `outside` removes those at a reference)."""
    dbar: np.ndarray
    """(N,) d̄ at each."""
    resting: int
    """How many drops came to rest (the share N / resting is a figure to report)."""


def draw(record: dict, obj: SimObject, params: InitialParams, regrasp: RegraspParams) -> InitialStates:
    """Resting poses of one object (its shard record and assets) where `params.approach`'s
    grasp fails: the MuJoCo trial's verdict for "any", every drop for "fixed" (`outside` decides)."""
    rng = np.random.default_rng([params.seed, int(hashlib.sha256(obj.object_id.encode()).hexdigest()[:8], 16)])
    poses = Settler(obj.xml).random_drops(obj.mesh.vertices, params.drops, rng, drop_square(params.region))
    grasps = np.asarray(record["grasp_T_obj_grasp"], dtype=np.float64)[np.asarray(record["grasp_success"], dtype=bool)]
    graspable = np.zeros(len(poses), dtype=bool)
    if params.approach == "any" and len(poses) and len(grasps):
        tried = np.argsort((poses[:, None] @ grasps[None])[:, :, 2, 2], axis=1)[:, :params.grasps_tried]  # approach nearest −z
        pairs = np.repeat(poses, tried.shape[1], axis=0)
        _, held = TopDownRegrasp(obj, regrasp).run(pairs, pairs @ grasps[tried.ravel()])  # one batch for the trial's threads
        graspable = held.reshape(len(poses), -1).any(axis=1)
    kept = poses[~graspable]
    dbar = label(kept, record)[0] if len(kept) else np.zeros(0)
    return InitialStates(kept, dbar, len(poses))


def drop_square(region: float | None) -> tuple[tuple[float, float], tuple[float, float]]:
    """((x min, x max), (y min, y max)) of the drops: `WORKSPACE_XY`, or the square of half-width
    `region` about its centre."""
    if region is None:
        return WORKSPACE_XY
    x, y = np.mean(WORKSPACE_XY, axis=1)
    return (x - region, x + region), (y - region, y + region)


def least_rise(starts: np.ndarray, refs: np.ndarray, com: np.ndarray) -> np.ndarray:
    """Per start (N, 4, 4), the least rise (m) of the centre of mass `com` (object frame) to any
    reference (G, 4, 4); negative where a reference is lower. A closed gripper on an open table
    can push, turn and topple an object, but raising it onto a higher face means tipping it over a
    bottom edge by a push at some height h, which holds (the pivot not sliding) only where the
    friction coefficient is at least (the centre of mass's horizontal distance from that edge) / h:
    2.5 for the primitives' book lying flat, 1.3 for the cracker box, 0.7 for the tissue pack,
    where the environment's contacts have 0.3–0.8 (BENCHMARKS.md, issue 18)."""
    def height(T: np.ndarray) -> np.ndarray:
        return (T[:, :3, :3] @ com + T[:, :3, 3])[:, 2]

    return height(refs).min() - height(starts)


def within_rise(states: InitialStates, refs: np.ndarray, com: np.ndarray, max_rise: float) -> InitialStates:
    """The starts from which a reference is at most `max_rise` (m) higher: the task where pushing
    and toppling can reach a reference."""
    keep = least_rise(states.T_world_obj, refs, com) <= max_rise
    return InitialStates(states.T_world_obj[keep], states.dbar[keep], states.resting)


def cached(record: dict, obj: SimObject, params: InitialParams, regrasp: RegraspParams, folder: Path) -> InitialStates:
    """`draw`, read from `folder` when the same assets and parameters drew it before."""
    settings = asdict(params)
    if settings["approach"] == "any":  # the key as it was before the setting, so that earlier draws stay valid
        del settings["approach"]
    key = canonical_json({"mesh": sha256_file(obj.assets / "mesh.obj"), "xml": sha256_file(obj.xml),
                          "params": settings, "regrasp": asdict(regrasp)})
    path = Path(folder) / f"{obj.object_id}-{hashlib.sha256(key.encode()).hexdigest()[:16]}.npz"
    if path.exists():
        with np.load(path) as saved:
            return InitialStates(saved["T_world_obj"], saved["dbar"], int(saved["resting"]))
    states = draw(record, obj, params, regrasp)
    with atomic_path(path, suffix=".npz") as partial:
        np.savez(partial, T_world_obj=states.T_world_obj, dbar=states.dbar, resting=states.resting)
    return states


def outside(states: InitialStates, refs: np.ndarray) -> InitialStates:
    """The starts not already within the success tolerances of a reference (G, 4, 4): the top-down
    trial decides graspability with the grasps it tried, and a start it calls non-graspable can
    still lie within 5 cm and 15° of a reference (of a symmetric copy, mostly: a marker lying
    turned about its own axis), which would end its episode a success at the first step."""
    if not len(states.T_world_obj):
        return states
    near = near_a_reference(states.T_world_obj, refs)
    return InitialStates(states.T_world_obj[~near], states.dbar[~near], states.resting)


def near_a_reference(poses: np.ndarray, refs: np.ndarray) -> np.ndarray:
    """Per pose (N, 4, 4), whether it lies within the success tolerances of one of the references
    (G, 4, 4), speeds aside: what a start must not be."""
    T = torch.from_numpy(poses)
    still = torch.zeros(len(T), dtype=T.dtype)
    return is_success(T, torch.from_numpy(refs)[None].expand(len(T), -1, -1, -1), still, still).numpy()
