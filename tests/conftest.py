"""Shared fixtures: the YCB mirror beside the checkout, and small real meshes."""

from __future__ import annotations

import tarfile
from pathlib import Path

import pytest

# In CI the repository is cloned next to shared/, exactly as /work/main sits next to /work/shared.
SHARED_YCB = Path(__file__).resolve().parents[2] / "shared" / "ycb"


@pytest.fixture(scope="session")
def mirror() -> Path:
    if not (SHARED_YCB / "google").is_dir():
        pytest.fail(f"YCB test mirror missing: expected {SHARED_YCB} (shared/ beside the repository checkout)")
    return SHARED_YCB


@pytest.fixture(scope="session")
def ycb_mesh(mirror, tmp_path_factory):
    """Extract one YCB scan (official archive layout) and return the path of its textured.obj."""
    root = tmp_path_factory.mktemp("ycb_meshes")

    def extract(object_id: str) -> Path:
        target = root / object_id / "google_16k" / "textured.obj"
        if not target.exists():
            with tarfile.open(mirror / "google" / f"{object_id}_google_16k.tgz") as tar:
                tar.extractall(root, filter="data")
        return target

    return extract


@pytest.fixture(scope="session")
def primitives_build(tmp_path_factory):
    """make(objects, seed, sampler) builds those primitives through every stage, with 80 grasps
    from the sampler each (the shipped SE(3)-diffusion checkpoint by default; enough for
    references, quick), and returns the build folder: one build per distinct request, shared by
    the modules that make it, so no caller may change it."""
    from gomp_data.datasets import open_source
    from gomp_data.pipelines.executors import LocalExecutor
    from gomp_data.pipelines.runner import BuildConfig, build, resolve_stages
    from gomp_data.pipelines.stages import default_params

    made: dict[tuple, Path] = {}

    def make(objects: list[str], seed: int = 0, sampler: str = "se3dif") -> Path:
        key = (tuple(objects), seed, sampler)
        if key not in made:  # the same build for every module that asks for it
            made[key] = out = tmp_path_factory.mktemp("primitives")
            params = default_params(sampler, candidates=80)
            config = BuildConfig(out=out, stages=resolve_stages(["shards"]), params=params, seed=seed)
            build(open_source("primitives"), config, LocalExecutor(2), only=objects)
        return made[key]

    return make


@pytest.fixture(scope="session")
def user_robot_file(tmp_path_factory) -> Path:
    """A Panda MJCF as a user brings one: the project's arm written out under other names
    (joints `joint1..7`, actuators `actuator1..7`, end-effector site `grip`), with a link mesh
    read from an `assets/` folder beside it, as MuJoCo Menagerie's files have them."""
    import re

    import mujoco
    import trimesh

    from gomp.envs import robot

    folder = tmp_path_factory.mktemp("user-robot")
    (folder / "assets").mkdir()
    trimesh.creation.box((0.1, 0.1, 0.1)).export(folder / "assets" / "link0.stl")
    spec = mujoco.MjSpec()
    robot.add_panda(spec)
    for i, name in enumerate(robot.JOINTS):
        spec.joint(name).name = f"joint{i + 1}"
        spec.actuator(name).name = f"actuator{i + 1}"
        spec.actuator(f"actuator{i + 1}").target = f"joint{i + 1}"
    spec.site(robot.TCP_SITE).name = "grip"
    xml = spec.to_xml()
    xml = re.sub(r"<compiler ([^>]*)/>", r'<compiler \1 meshdir="assets"/>', xml, count=1)
    xml = xml.replace("<worldbody>", '<asset><mesh name="link0" file="link0.stl"/></asset>\n  <worldbody>', 1)
    xml = xml.replace('<body name="panda_link0">',
                      '<body name="panda_link0">\n<geom type="mesh" mesh="link0" contype="0" conaffinity="0" mass="0"/>', 1)
    path = folder / "panda.xml"
    path.write_text(xml)
    return path
