"""Grasp labels in ACRONYM's HDF5 layout (Eppner et al. 2021), both ways.

Export lets other tools read our labels; import lets a user who has ACRONYM train the sampler on
it. ACRONYM stores the inertia with its off-diagonal signs flipped relative to the standard
tensor; we flip them on the way out and back on the way in.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from gomp_data.errors import ConfigError
from gomp_data.files import atomic_path
from gomp_data.grasps.artifacts import load_grasps
from gomp_data.gripper import MAX_OPENING

MOTION = ("closing_linear", "closing_angular", "shaking_linear", "shaking_angular")
"""Our names of ACRONYM's grasps/qualities/flex/object_motion_during_{phase}_{kind}."""


@dataclass
class AcronymGrasps:
    transforms: np.ndarray
    """(N, 4, 4) gripper base poses in the (scaled) mesh frame."""
    object_in_gripper: np.ndarray
    """(N,) int64 success labels."""
    motion: dict[str, np.ndarray]
    object_file: str
    scale: float
    mass: float
    density: float
    friction: float
    volume: float
    com: np.ndarray
    inertia: np.ndarray
    """Standard inertia tensor about the centre of mass (signs as in physics, not as stored)."""


def _flip_off_diagonal(inertia: np.ndarray) -> np.ndarray:
    flip = -np.ones((3, 3)) + 2 * np.eye(3)
    return np.asarray(inertia, dtype=np.float64) * flip


def _motion_key(name: str) -> str:
    phase, kind = name.split("_")
    return f"grasps/qualities/flex/object_motion_during_{phase}_{kind}"


def write_acronym(path: str | Path, grasps: AcronymGrasps) -> None:
    """Write one ACRONYM-layout file (deflate-compressed), atomically."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w", track_order=True) as f:
        def put(key, value, **kw):
            f.create_dataset(key, data=value, track_times=False, **kw)

        put("gripper/type", "panda")
        put("gripper/configuration", np.array([MAX_OPENING / 2]))
        put("object/file", grasps.object_file)
        for key in ("scale", "mass", "density", "friction", "volume"):
            put(f"object/{key}", float(getattr(grasps, key)))
        put("object/com", np.asarray(grasps.com, dtype=np.float64))
        put("object/inertia", _flip_off_diagonal(grasps.inertia))
        put("grasps/transforms", np.asarray(grasps.transforms, dtype=np.float64), compression="gzip")
        put("grasps/qualities/flex/object_in_gripper", np.asarray(grasps.object_in_gripper, dtype=np.int64), compression="gzip")
        for name in MOTION:
            put(_motion_key(name), np.asarray(grasps.motion[name], dtype=np.float64), compression="gzip")


def read_acronym(path: str | Path) -> AcronymGrasps:
    """Read an ACRONYM file (ours or the original data set's)."""
    with h5py.File(path, "r") as f:
        def scalar(key):
            value = f[key][()]
            return value.decode() if isinstance(value, bytes) else value

        return AcronymGrasps(
            transforms=f["grasps/transforms"][()],
            object_in_gripper=f["grasps/qualities/flex/object_in_gripper"][()].astype(np.int64),
            motion={name: f[_motion_key(name)][()] for name in MOTION if _motion_key(name) in f},
            object_file=str(scalar("object/file")),
            scale=float(scalar("object/scale")),
            mass=float(scalar("object/mass")),
            density=float(scalar("object/density")),
            friction=float(scalar("object/friction")),
            volume=float(scalar("object/volume")),
            com=f["object/com"][()],
            inertia=_flip_off_diagonal(f["object/inertia"][()]),
        )


def from_annotation(meta: dict, grasps: dict[str, np.ndarray], friction: float, object_file: str) -> AcronymGrasps:
    """The simulated (collision-free) grasps of one object, in the frame of its `mesh.obj`."""
    simulated = ~grasps["collision"]
    return AcronymGrasps(
        transforms=grasps["T_obj_grasp"][simulated],
        object_in_gripper=grasps["success"][simulated].astype(np.int64),
        motion={name: grasps[name][simulated] for name in MOTION},
        object_file=object_file,
        scale=1.0,
        mass=meta["mass"],
        density=meta["density"],
        friction=friction,
        volume=meta["volume"],
        com=np.asarray(meta["com"]),
        inertia=np.asarray(meta["inertia"]),
    )


def export_build(out: str | Path, dest: str | Path) -> list[Path]:
    """Every object's simulated grasps of a build, as `dest/<object_id>.h5` in ACRONYM's layout
    (the trial's friction from the stage record, the mesh by its absolute path). ConfigError when
    the build has no grasps stage done."""
    folders = sorted(p for p in Path(out).glob("objects/*/grasps") if (p / "summary.json").is_file())
    if not folders:
        raise ConfigError(f"{out} has no grasps (run gomp-data build --stages assets,grasps first)")
    written = []
    for folder in folders:
        object_dir = folder.parent
        meta = json.loads((object_dir / "assets" / "meta.json").read_text())
        friction = json.loads((object_dir / "stage-grasps.json").read_text())["params"]["trial"]["friction"]
        mesh_file = str((object_dir / "assets" / "mesh.obj").resolve())
        path = Path(dest) / f"{object_dir.name}.h5"
        write_acronym(path, from_annotation(meta, load_grasps(folder), friction, mesh_file))
        written.append(path)
    return written
