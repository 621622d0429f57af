"""The arm's occlusion of the student's cameras (`gomp.envs.occlusion`): the segment tests on
hand-made shapes, and what the arm hides against MuJoCo's own ray cast with the hand over a real
object."""

from __future__ import annotations

import dataclasses
import functools
import itertools

import mujoco
import numpy as np
import pytest
import torch

from gomp.envs.gomp_env import GompEnv
from gomp.envs.initial import InitialParams
from gomp.envs.observations import CAMERAS
from gomp.envs.observer import PartialClouds
from gomp.envs import robot
from gomp.envs.occlusion import ArmShapes, arm_geoms, hidden, ray_cast_hidden, through_boxes, through_capsules

CONFIG = dict(episode_steps=60, initial=InitialParams(drops=32, grasps_tried=8), threads=2, partial_cloud=True)


def test_a_segment_is_hidden_by_a_capsule_or_box_it_passes_through_and_not_by_one_beside_or_beyond_it():
    """In the shape's own frame: a capsule along z, a box about the origin."""
    start = torch.tensor([-0.5, 0.0, 0.0]).expand(5, 3)
    ends = torch.tensor([[0.5, 0.0, 0.0], [0.5, 0.0, 0.1], [0.5, 0.03, 0.0], [-0.1, 0.0, 0.0], [0.5, 0.0, 0.03]])

    def each(*values: float) -> torch.Tensor:
        return torch.tensor(values).expand(len(ends), len(values)).squeeze(-1)

    # through its middle; through its axis off the middle; passing 0.015 beside it; ending before it; through it
    assert through_capsules(start, ends, each(0.2), each(0.01)).tolist() == [True, True, False, False, True]
    # a sphere of radius 0.02 at the origin
    assert through_capsules(start, ends, each(0.0), each(0.02)).tolist() == [True, False, True, False, True]
    assert through_boxes(start, ends, each(0.01, 0.01, 0.02)).tolist() == [True, False, False, False, True]
    assert through_boxes(start, ends, each(0.01, 0.02, 0.01)).tolist() == [True, False, True, False, False]


def panda(mesh: bool = False) -> mujoco.MjModel:
    """The project's arm alone; with `mesh`, a user's mesh on its last link as well: a wedge whose
    bounding box's centre lies centimetres off the geom's origin, so that the box's offset counts."""
    spec = mujoco.MjSpec()
    robot.add_panda(spec)
    if mesh:
        corners = [[0, 0, 0], [0.25, 0, 0], [0, 0.12, 0], [0, 0, 0.12], [0.25, 0, 0.02], [0, 0.12, 0.02]]
        spec.add_mesh(name="wedge", uservert=np.ravel(corners).tolist())
        spec.body("panda_link7").add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="wedge", pos=[0.05, 0.02, 0.1],
                                          contype=0, conaffinity=0)
    return spec.compile()


def at_random_joints(model: mujoco.MjModel, rng: np.random.Generator) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[:7] = rng.uniform(model.jnt_range[:7, 0], model.jnt_range[:7, 1])
    mujoco.mj_forward(model, data)
    return data


EYES = np.array([camera.position for camera in CAMERAS])
AXES = torch.tensor(np.array([camera.axes() for camera in CAMERAS]), dtype=torch.float32)


def ours(model: mujoco.MjModel, data: mujoco.MjData, points: np.ndarray, **shape) -> np.ndarray:
    """`hidden` for one scene's points [M,3], their bounding box as the hull; `shape` replaces
    fields of the arm's pose."""
    geoms = arm_geoms(model, -1)
    arm = dataclasses.replace(ArmShapes(model, [geoms]).pose([data]), **shape)
    corners = np.array(list(itertools.product(*zip(points.min(0), points.max(0)))))
    as_tensor = functools.partial(torch.tensor, dtype=torch.float32)
    return hidden(as_tensor(EYES), AXES, as_tensor(points[None]), as_tensor(corners[None]), arm)[0].numpy()


def test_the_arm_at_random_joint_positions_hides_what_mujocos_ray_cast_finds():
    """Every link's capsule and the hand's boxes, turned every way: the rotations, the capsules'
    lengths and radii and the image test's culling all count."""
    model, rng = panda(), np.random.default_rng(0)
    differ = behind = by_capsules = 0
    for _ in range(40):
        data = at_random_joints(model, rng)
        centre, half = rng.uniform([0.3, -0.2, 0.05], [0.7, 0.2, 0.3]), rng.uniform(0.03, 0.12, 3)
        points = centre + rng.uniform(-1, 1, (400, 3)) * half
        theirs = ray_cast_hidden(model, data, -1, EYES, points)
        differ += (ours(model, data, points) != theirs).sum()
        behind += theirs.sum()
        by_capsules += ours(model, data, points, half_sizes=torch.zeros(3, 3)).sum()
    assert behind > 500 and by_capsules > 300, (behind, by_capsules)  # both kinds of shape hide enough to tell
    assert differ <= 10, differ  # of 48,000 pairs: none but a float32 graze


def test_a_users_mesh_is_covered_by_its_bounding_box():
    model, rng = panda(mesh=True), np.random.default_rng(1)
    wedge = int(np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_MESH)[0])
    assert wedge in arm_geoms(model, -1) and np.linalg.norm(model.geom_aabb[wedge, :3]) > 0.03
    missed = behind = 0
    for _ in range(30):
        data = at_random_joints(model, rng)
        beyond = data.geom_xpos[wedge] - EYES[rng.integers(len(CAMERAS), size=300)]  # past the wedge from a camera
        points = data.geom_xpos[wedge] + rng.normal(size=(300, 3)) * 0.08 + 0.2 * beyond / np.linalg.norm(beyond, axis=1, keepdims=True)
        theirs = ray_cast_hidden(model, data, -1, EYES, points)
        missed += (theirs & ~ours(model, data, points)).sum()
        behind += theirs.sum()
    assert behind > 200 and missed == 0, (behind, missed)


@pytest.fixture(scope="module")
def build(primitives_build, tmp_path_factory):
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("GOMP_DATA_CACHE", str(tmp_path_factory.mktemp("cache")))
        yield primitives_build(["cracker_box"], seed=5)


def hand_over_the_object(env: GompEnv, steps: int = 25) -> None:
    """Drive every hand to 2 cm over its object's top: the cameras' view of the top then runs
    past the hand."""
    for _ in range(steps):
        state, cloud = env.state(), env.get_observations()["cloud"].double().numpy()
        target = np.concatenate([state["T_obj"][:, :2, 3], cloud[..., 2].max(1, keepdims=True) + 0.02], axis=1)
        action = np.zeros((env.num_envs, 6))
        action[:, :3] = np.clip((target - state["tcp"]) / env.action_scale[0], -1, 1)
        env.step(torch.as_tensor(action, dtype=torch.float32))


def ray_hidden(env: GompEnv, i: int, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """MuJoCo's ray cast of which points [M,3] environment i's arm hides from each camera [M,C]."""
    eyes = np.array([camera.position for camera in CAMERAS])
    return ray_cast_hidden(env.models[i], env.data[i], env.slot[i].scene.body, eyes, points, margin)


@pytest.mark.parametrize("arm", ["project", "user"])
def test_the_arm_hides_what_mujocos_ray_cast_finds_behind_it(arm, build, user_robot_file, monkeypatch, tmp_path):
    """The project's arm, and a user's robot file with a mesh among its geoms (tested as its box)."""
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path.parent / "initial-cache"))
    theirs = {"robot": str(user_robot_file), "robot_site": "grip"} if arm == "user" else {}
    env = GompEnv(build, 2, seed=4, **CONFIG, **theirs)
    assert (arm == "user") == any(env.models[0].geom_type[env.slot[0].scene.arm_geoms] == mujoco.mjtGeom.mjGEOM_MESH)
    hand_over_the_object(env)
    state = env.state()
    T = torch.as_tensor(state["T_obj"], dtype=torch.float32)
    local = env.observer.points[env.observer.object]  # every surface sample, object frame
    world = torch.baddbmm(T[:, None, :3, 3], local, T[:, :3, :3].transpose(1, 2))
    arm = env.arm.pose(env.data)
    ours = hidden(env.observer.cameras.eyes, env.observer.cameras.axes, world, world, arm)
    for i in range(2):
        theirs = ray_hidden(env, i, world[i].double().numpy())
        assert theirs.mean() > 0.02, "the hand hides too little of the object for the test to tell"
        assert (ours[i].numpy() != theirs).mean() < 0.005, (i, (ours[i].numpy() != theirs).mean(), theirs.mean())
    env.close()


def test_a_partial_cloud_keeps_only_the_points_its_camera_sees_past_the_arm(build, monkeypatch, tmp_path):
    """One camera's cloud with the hand over the object: given the arm's pose, none of its points
    has an arm geom in front of it by MuJoCo's ray cast; without it, on the same state, some do."""
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path.parent / "initial-cache"))
    env = GompEnv(build, 2, seed=4, **CONFIG)
    hand_over_the_object(env)
    behind = ray_hidden(env, 0, env.get_observations()["cloud"][0].double().numpy()).mean(0)
    camera = int(np.argmax(behind))  # the camera the hand hides most of the object from
    one = PartialClouds(2, cameras=(CAMERAS[camera],), depth_noise=0.0)
    for i in range(2):
        one.set_objects(env.slot[i].surface[0] * env.physics[i].scale, env.slot[i].surface[1], [i])
    arm = env.arm.pose(env.data)
    blocked = {}
    for name, given in (("arm", arm), ("none", None)):
        cloud = one(env.state()["T_obj"], given)[0].double().numpy()
        blocked[name] = [ray_hidden(env, i, cloud[i], margin=0.002)[:, camera].mean() for i in range(2)]
    env.close()
    assert max(blocked["arm"]) == 0.0 and min(blocked["none"]) > 0.01, blocked
