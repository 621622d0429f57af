"""GompEnv on a real primitives build: the VecEnv contract, the reward as `gomp.field` computes
it, non-graspable initial states, randomisation within its ranges, and determinism."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from tensordict import TensorDict

from gomp.envs.gomp_env import EnvConfig, GompEnv
from gomp.envs.initial import InitialParams, InitialStates, least_rise, near_a_reference, outside
from gomp.field import SUCCESS_BONUS, GraspabilityField, is_success, pose_distance, reaching_reward, shaped_reward, total_reward
from gomp.field.symmetry import symmetries
from gomp_data import shards
from gomp_data.poses import from_rotation_6d, rotation_angle, to_qpos
from gomp_data.grasps.compare import successful
from gomp_data.sim import RegraspParams, SimObject, TopDownRegrasp

CONFIG = dict(episode_steps=6, initial=InitialParams(drops=32, grasps_tried=8), threads=2)


@pytest.fixture(scope="module")
def build(primitives_build, tmp_path_factory):
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("GOMP_DATA_CACHE", str(tmp_path_factory.mktemp("cache")))
        out = primitives_build(["cracker_box"], seed=5)
        yield out


@pytest.fixture
def env(build, monkeypatch, tmp_path):
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path.parent / "initial-cache"))
    made = GompEnv(build, 4, seed=3, **CONFIG)
    yield made
    made.close()


def object_state(env: GompEnv) -> tuple[np.ndarray, np.ndarray]:
    state = env.state()
    return state["T_obj"], state["tcp"]


def test_the_vecenv_contract(env):
    obs = env.get_observations()
    assert isinstance(obs, TensorDict) and obs.batch_size == torch.Size([4])
    assert obs["policy"].dtype == torch.float32 and obs["policy"].shape == (4, 7 + 7 + 9 + 6 + 9 + 6)
    assert obs["cloud"].shape == (4, 512, 3) and obs["privileged"].shape == (4, 11)
    assert obs["proprio"].shape == (4, 7 + 3 + 6 + 6) and obs["graspability"].shape == (4, 1 + 3 + 6)
    assert env.num_actions == 6 and env.max_episode_length == 6
    for step in range(1, 7):
        obs, reward, done, extras = env.step(torch.zeros(4, 6))
        assert reward.shape == (4,) and reward.dtype == torch.float32 and torch.isfinite(reward).all()
        assert done.dtype == torch.bool and extras["time_outs"].dtype == torch.bool
        if step < 6:
            assert not done.any() and (env.episode_length_buf == step).all()
    assert done.all() and extras["time_outs"].all()  # still, the object neither succeeds nor falls off
    assert (env.episode_length_buf == 0).all()


def test_only_finished_environments_reset(env):
    env.step(torch.zeros(4, 6))
    before, _ = object_state(env)
    data = env.data[1]  # push environment 1's object off the table
    data.qpos[env.slot[1].scene.qpos:env.slot[1].scene.qpos + 2] = (2.0, 0.0)
    mujoco.mj_forward(env.models[1], data)
    _, reward, done, extras = env.step(torch.zeros(4, 6))
    assert done.tolist() == [False, True, False, False] and extras["time_outs"].tolist() == [False, True, False, False]
    assert env.episodes[-1]["off_table"] and not env.episodes[-1]["success"] and reward[1] < 0  # the shaping of the move off
    after, _ = object_state(env)
    assert env.episode_length_buf.tolist() == [2, 0, 2, 2]
    assert 0.2 < after[1, 0, 3] < 0.8  # a fresh resting pose in the workspace
    still = [0, 2, 3]
    np.testing.assert_allclose(after[still, :3, 3], before[still, :3, 3], atol=0.02)


def test_an_unstable_simulation_ends_its_episode_as_a_time_out(env):
    env.step(torch.zeros(4, 6))
    env.data[2].qvel[env.slot[2].scene.dof] = 1e12  # past MuJoCo's limit: it warns and resets the data
    _, reward, done, extras = env.step(torch.zeros(4, 6))
    assert done.tolist() == [False, False, True, False] and extras["time_outs"].tolist() == [False, False, True, False]
    assert reward[2] == 0.0 and env.episodes[-1]["unstable"] and not env.episodes[-1]["success"]
    assert env.episode_length_buf.tolist() == [2, 2, 0, 2]


def test_a_reference_pose_at_rest_succeeds_with_the_bonus(env):
    """Environment 0's object put on its first reference: the episode ends a success, not a
    time-out, and its reward is the shaping plus the bonus."""
    scene, data = env.slot[0].scene, env.data[0]
    data.qpos[scene.qpos:scene.qpos + 7] = to_qpos(env.field.refs[0, :1].numpy())[0]
    data.qvel[:] = 0.0
    mujoco.mj_forward(env.models[0], data)
    _, reward, done, extras = env.step(torch.zeros(4, 6))
    assert done.tolist() == [True, False, False, False] and not extras["time_outs"][0]
    assert env.episodes[-1]["success"] and not env.episodes[-1]["off_table"]
    assert abs(reward[0] - SUCCESS_BONUS) < 0.3 * 1.2  # the bonus and one step's shaping, |γφ′ − φ| < k1 (1 + w_r)


def test_the_reward_is_the_fields_on_the_recorded_states(env):
    poses0, tcp0 = object_state(env)
    reference = GraspabilityField(env.field.refs.clone(), env.field.keypoints.clone(), env.field.diagonal.clone(),
                                  env.field.mask.clone())
    reference.reset(torch.from_numpy(poses0))
    actions = torch.tensor([[0.3, 0.0, -0.5, 0.0, 0.0, 0.2]]).repeat(4, 1)
    reach = torch.from_numpy(np.linalg.norm(tcp0 - poses0[:, :3, 3], axis=1))
    for _ in range(3):
        _, reward, done, _ = env.step(actions)
        assert not done.any()
        poses, tcp = object_state(env)
        reach_now = torch.from_numpy(np.linalg.norm(tcp - poses[:, :3, 3], axis=1))
        expected = total_reward(reaching_reward(reach, reach_now), reference.step(torch.from_numpy(poses)).reward)
        torch.testing.assert_close(reward, expected.float())
        reach = reach_now


def test_initial_states_are_not_graspable(env, build):
    """No reference's own top-down grasp (independent of the grasps the drawing tried) holds the
    object in any of its starting poses, and d̄ is recorded beside each."""
    sets = shards.open(str(build))
    record = sets.record("cracker_box")
    obj = SimObject(sets.local_assets("cracker_box"))
    initial = env.objects[0].initial
    assert 0 < len(initial.T_world_obj) <= initial.resting and len(initial.dbar) == len(initial.T_world_obj)
    poses = initial.T_world_obj[:6]
    grasps = np.asarray(record["ref_T_obj_grasp"], dtype=np.float64)
    trial = TopDownRegrasp(obj, RegraspParams.from_build(sets.manifest["build"]))
    for pose in poses:
        _, held = trial.run(np.repeat(pose[None], len(grasps), 0), pose @ grasps)
        assert not held.any()


def test_randomisation_stays_within_its_ranges(env):
    cfg = EnvConfig(**CONFIG)
    scene = env.slot[0].scene
    for _ in range(12):
        env._reset(np.arange(4))
        for model, physics in zip(env.models, env.physics):
            assert cfg.object_friction[0] <= model.geom_friction[scene.object_geoms[0], 0] <= cfg.object_friction[1]
            assert cfg.table_friction[0] <= model.geom_friction[scene.table_geom, 0] <= cfg.table_friction[1]
            assert physics.scale in cfg.scales
            density = model.body_mass[scene.body] / (scene.volume * physics.scale**3)
            assert cfg.density[0] <= density <= cfg.density[1]
            # the constants MuJoCo derives from masses follow the new mass (mj_setConst): stale
            # ones made light objects blow up
            assert model.body_subtreemass[scene.body] == pytest.approx(model.body_mass[scene.body])
            hull = model.geom_dataid[scene.object_geoms[0]]
            base = scene.models[1.0].mesh_vert[scene.models[1.0].mesh_vertadr[hull]]
            np.testing.assert_allclose(model.mesh_vert[model.mesh_vertadr[hull]], base * physics.scale, rtol=1e-5)
    assert len({p.scale for p in env.physics}) > 1 or len(cfg.scales) == 1


def test_the_same_seed_gives_the_same_first_steps(build, monkeypatch, tmp_path):
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path))
    actions = torch.from_numpy(np.random.default_rng(0).uniform(-1, 1, (100, 3, 6))).float()
    runs = []
    for _ in range(2):
        env = GompEnv(build, 3, seed=11, **(CONFIG | {"episode_steps": 40}))
        runs.append([(obs.clone(), reward) for obs, reward, *_ in (env.step(a) for a in actions)])
        env.close()
    for (obs_a, reward_a), (obs_b, reward_b) in zip(*runs):
        assert all(torch.equal(obs_a[k], obs_b[k]) for k in ("policy", "cloud", "privileged"))
        assert torch.equal(reward_a, reward_b)


def test_a_user_robot_file_drives_the_same_episodes(env, build, user_robot_file, monkeypatch, tmp_path):
    """`robot=FILE`: the user's arm found by its site gives the project's arm's observations,
    reset and steps alike (the same arm written under other names)."""
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path.parent / "initial-cache"))
    theirs = GompEnv(build, 4, seed=3, robot=str(user_robot_file), robot_site="grip", **CONFIG)
    try:
        assert theirs.models[0].body("robot/panda_link0").id > 0 and theirs.models[0].mesh("robot/link0").id >= 0  # theirs
        torch.testing.assert_close(theirs.get_observations()["policy"], env.get_observations()["policy"], atol=1e-4, rtol=0)
        actions = torch.tensor([[0.5, -0.2, -0.5, 0.0, 0.3, 0.0]]).repeat(4, 1)
        for _ in range(3):
            mine, _, _, _ = env.step(actions)
            user, _, _, _ = theirs.step(actions)
        torch.testing.assert_close(user["policy"], mine["policy"], atol=1e-3, rtol=0)
    finally:
        theirs.close()


def test_the_students_partial_cloud_is_on_the_object(build, monkeypatch, tmp_path):
    """`partial_cloud=True` adds the `partial` group: 512 points of each environment's object as
    the cameras see it, at its pose and scale, within the depth noise of the full cloud's surface."""
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path.parent / "initial-cache"))
    env = GompEnv(build, 3, seed=4, partial_cloud=True, **CONFIG)
    try:
        for _ in range(2):
            obs, _, _, _ = env.step(torch.rand(3, 6) * 2 - 1)
            assert obs["partial"].shape == (3, 512, 3) and obs["partial"].dtype == torch.float32
            for partial, full in zip(obs["partial"].numpy(), obs["cloud"].numpy()):
                assert np.percentile(cKDTree(full).query(partial)[0], 90) < 0.02  # the full cloud is a sparser sample
    finally:
        env.close()


def test_the_students_grasp_target_is_a_reference_grasp_moved_with_the_object(env, build):
    """`graspability`: d̄ as the critic sees it, and a grasp that, taken back into the object's
    frame, is one of the build's reference grasps at the episode's scale."""
    env.step(torch.rand(4, 6) * 2 - 1)
    obs, state = env.get_observations(), env.state()
    record = shards.open(str(build)).record("cracker_box")
    grasps = np.asarray(record["ref_T_obj_grasp"], dtype=np.float64)
    torch.testing.assert_close(obs["graspability"][:, 0], obs["privileged"][:, 1])
    for i in range(4):
        target = obs["graspability"][i].double().numpy()
        local = np.linalg.inv(state["T_obj"][i]) @ from_rotation_6d(target[None, 4:], target[None, 1:4])[0]
        scaled = grasps.copy()
        scaled[:, :3, 3] *= env.physics[i].scale
        assert np.abs(scaled - local).max(axis=(1, 2)).min() < 1e-4


def test_perturbed_starts_are_references_pushed_out_of_the_tolerances(build, monkeypatch, tmp_path):
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path.parent / "initial-cache"))
    env = GompEnv(build, 4, seed=2, starts="perturbed", **CONFIG)
    try:
        refs = env.field.refs[0].numpy()
        for _ in range(5):
            env._reset(np.arange(4))
            poses, _ = object_state(env)
            for i, pose in enumerate(poses):
                scaled = refs.copy()  # the references at this episode's scale, as the field holds them
                scaled[:, 2, 3] = env.field.refs[i, :, 2, 3].numpy()
                shift = np.linalg.norm(pose[:2, 3] - scaled[:, :2, 3], axis=1)
                angle = np.degrees(np.arccos(np.clip((np.trace(scaled[:, :3, :3].transpose(0, 2, 1) @ pose[:3, :3], axis1=1, axis2=2) - 1) / 2, -1, 1)))
                assert ((shift >= 0.05) | (angle >= 15.0)).all() and shift.min() <= 0.081  # near a reference, not within its tolerances
    finally:
        env.close()
    with pytest.raises(ValueError, match="starts="):
        GompEnv(build, 1, starts="anywhere", **CONFIG)
    with pytest.raises(ValueError, match="perturbation="):
        GompEnv(build, 1, starts="perturbed", perturbation=0.1, **CONFIG)


def test_a_smaller_perturbation_starts_nearer(build, monkeypatch, tmp_path):
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path.parent / "initial-cache"))
    env = GompEnv(build, 4, seed=2, starts="perturbed", perturbation=0.3, **CONFIG)
    try:
        for _ in range(5):
            env._reset(np.arange(4))
            poses, _ = object_state(env)
            for i, pose in enumerate(poses):
                refs = env.field.refs[i].numpy()
                shift = np.linalg.norm(pose[:2, 3] - refs[:, :2, 3], axis=1)
                angle = np.degrees(np.arccos(np.clip((np.trace(refs[:, :3, :3].transpose(0, 2, 1) @ pose[:3, :3], axis1=1, axis2=2) - 1) / 2, -1, 1)))
                assert ((shift >= 0.05) | (angle >= 15.0)).all()  # outside every reference's tolerances
                assert ((shift <= 0.3 * 0.08 + 1e-3) & (angle <= 0.3 * 90 + 0.5)).any()  # near one of them
    finally:
        env.close()


def test_mixed_starts_draw_both_kinds(build, monkeypatch, tmp_path):
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path.parent / "initial-cache"))
    env = GompEnv(build, 4, seed=3, starts="mixed", **CONFIG)
    try:
        kinds = []
        for _ in range(5):
            env._reset(np.arange(4))
            poses, _ = object_state(env)
            for i, pose in enumerate(poses):
                initial = env.slot[i].initial.T_world_obj.copy()
                initial[:, 2, 3] *= env.physics[i].scale
                cached = np.abs(initial - pose).max(axis=(1, 2)).min() < 1e-6
                near = np.linalg.norm(pose[:2, 3] - env.field.refs[i, :, :2, 3].numpy(), axis=1).min() <= 0.081
                assert cached or near
                assert env.start_kind[i] == ("non-graspable" if cached else "perturbed")
                kinds.append(cached)
        assert 0 < sum(kinds) < len(kinds)
    finally:
        env.close()


def test_a_largest_rise_keeps_the_starts_a_topple_can_reach(env, build, monkeypatch, tmp_path):
    """`max_rise` keeps the starts from which some reference's centre of mass (trimesh's, of the
    moved mesh) is at most that much higher. The cracker box lies flat in every start here and
    stands on a side in its references: each needs a lift of centimetres, so a bound below that
    leaves it out, with the reason, and a bound above keeps every start."""
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path.parent / "initial-cache"))
    sets = shards.open(str(build))
    mesh = SimObject(sets.local_assets("cracker_box")).mesh
    height = lambda T: mesh.copy().apply_transform(T).center_mass[2]  # noqa: E731
    starts, refs = env.objects[0].initial.T_world_obj, env.objects[0].refs
    rises = np.array([min(height(r) for r in refs) - height(s) for s in starts])
    assert rises.min() > 0.03
    kept = GompEnv(build, 2, seed=3, max_rise=float(np.median(rises)), **CONFIG)
    try:
        chosen = kept.objects[0].initial.T_world_obj
        assert 0 < len(chosen) < len(starts) and len(chosen) == (rises <= np.median(rises)).sum()
        assert all(min(height(r) for r in refs) - height(s) <= np.median(rises) + 1e-9 for s in chosen)
    finally:
        kept.close()
    with pytest.raises(ValueError, match="at most 0.01 m higher"):
        GompEnv(build, 2, seed=3, max_rise=0.01, **CONFIG)


def test_a_fixed_approach_also_starts_on_the_faces_a_grasp_works_from(env, build, monkeypatch, tmp_path):
    """With `approach="fixed"` a start is any resting drop the gripper at its fixed approach
    pose cannot grasp, that is, outside the tolerances of every reference: the same drops as the
    free gripper's starts ("any"), all of those and more, the more being poses where a top-down
    grasp works once the gripper moves to the object (a box on its side, pushed away)."""
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path.parent / "initial-cache"))
    with pytest.raises(ValueError, match="approach='free'"):
        GompEnv(build, 2, seed=3, approach="free", **CONFIG)
    fixed = GompEnv(build, 2, seed=3, approach="fixed", **CONFIG)
    try:
        obj = fixed.objects[0]
        starts, free = obj.initial.T_world_obj, env.objects[0].initial.T_world_obj
        assert obj.initial.resting == env.objects[0].initial.resting
        assert not near_a_reference(starts, obj.start_refs).any()
        gap = np.abs(starts[:, None] - free[None]).max((2, 3))  # [fixed, free]: how far apart each pair of poses is
        assert (gap.min(0) < 1e-12).all() and len(starts) > len(free), (len(starts), len(free))
        extra = starts[gap.min(1) > 1e-12]
        sets = shards.open(str(build))
        grasps = successful(sets.record("cracker_box"))
        trial = TopDownRegrasp(SimObject(sets.local_assets("cracker_box")), RegraspParams.from_build(sets.manifest["build"]))
        tried = CONFIG["initial"].grasps_tried
        for pose in extra:
            upright = np.argsort((pose @ grasps)[:, 2, 2])[:tried]  # those approaching most nearly from above, as the drawing tries
            _, held = trial.run(np.repeat(pose[None], tried, 0), pose @ grasps[upright])
            assert held.any(), "a start the free gripper fails on too belongs to both sets"
    finally:
        fixed.close()


def test_a_drop_region_starts_the_object_nearer_the_gripper_home(env, build, monkeypatch, tmp_path):
    """`drop_region` drops the starts within a smaller square about the point under the gripper
    home: a box set down on an edge falls over, which moves it by up to half its size, but no
    farther, and the starts lie nearer than the whole workspace's."""
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path.parent / "initial-cache"))
    near = GompEnv(build, 2, seed=3, drop_region=0.03, **CONFIG)
    try:
        off = np.abs(near.objects[0].initial.T_world_obj[:, :2, 3] - [0.5, 0.0]).max(1)
        assert len(off) and off.max() < 0.03 + near.objects[0].diagonal / 2  # the drawing is at the object's own scale
    finally:
        near.close()
    whole = np.abs(env.objects[0].initial.T_world_obj[:, :2, 3] - [0.5, 0.0]).max(1)
    assert np.median(off) < np.median(whole) / 1.5, (off.max(), np.median(off), np.median(whole))


def test_the_reach_term_can_measure_to_the_surface(build, monkeypatch, tmp_path):
    """With `reach_to="surface"` the reach term shapes the hand's distance to the nearest point
    of the object's cloud (the observation's, recomputed here from it), which is shorter than the
    distance to the object's centre."""
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path.parent / "initial-cache"))
    env = GompEnv(build, 4, seed=3, reach_to="surface", **CONFIG)
    try:
        obs, _, _, _ = env.step(torch.tensor([[0.2, 0.0, -0.8, 0.0, 0.0, 0.0]]).repeat(4, 1))
        poses, tcp = object_state(env)
        nearest = np.linalg.norm(obs["cloud"].double().numpy() - tcp[:, None], axis=-1).min(1)
        np.testing.assert_allclose(env.reach.numpy(), nearest, atol=1e-5)
        assert (env.reach.numpy() < np.linalg.norm(tcp - poses[:, :3, 3], axis=1)).all()
    finally:
        env.close()
    with pytest.raises(ValueError, match="reach_to"):
        GompEnv(build, 2, reach_to="hand", **CONFIG)


def test_symmetric_references_count_a_half_turned_box_as_its_reference(build, monkeypatch, tmp_path):
    """With `symmetric`, the box's references come with its half turns (D2: four poses each),
    every copy's grasp is its reference's grasp in the world at the episode's scale, and the box
    put on its first reference half-turned ends the episode a success; without, it does not."""
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path.parent / "initial-cache"))
    group = symmetries(SimObject(shards.open(str(build)).local_assets("cracker_box")).mesh)
    assert len(group) == 4
    ends = {}
    for symmetric in (False, True):
        env = GompEnv(build, 2, seed=3, symmetric=symmetric, **CONFIG)
        try:
            obj, G = env.objects[0], int(env.field.mask[0].sum())
            assert G == len(obj.refs) * (4 if symmetric else 1)
            starts = torch.from_numpy(obj.initial.T_world_obj)
            still = torch.zeros(len(starts), dtype=starts.dtype)
            closed = torch.from_numpy(obj.references()[0])[None].expand(len(starts), -1, -1, -1)
            assert len(starts) and not is_success(starts, closed, still, still).any()  # no start is already a success
            world = (env.field.refs[0, :G] @ env.ref_grasps[0, :G]).numpy().reshape(len(obj.refs), -1, 4, 4)
            np.testing.assert_allclose(world, np.broadcast_to(world[:, :1], world.shape), atol=1e-9)
            surface = obj.surface[0] * env.physics[0].scale  # the dense sample at the episode's scale, object frame
            placed = cKDTree(surface @ env.field.refs[0, 0, :3, :3].numpy().T + env.field.refs[0, 0, :3, 3].numpy())
            for copy in env.field.refs[0, :G].numpy().reshape(len(obj.refs), -1, 4, 4)[0]:
                moved = surface @ copy[:3, :3].T + copy[:3, 3]
                assert placed.query(moved)[0].mean() < 0.005  # each copy puts the surface where the reference does
            turns = group.copy()
            turns[:, :3, 3] *= env.physics[0].scale  # the symmetry's centre moves with the scaled surface
            strict = env.field.refs[0, :len(obj.refs)]
            turned = torch.from_numpy(env.field.refs[0, 0].numpy() @ turns[1:])
            far = rotation_angle(turned[:, None, :3, :3], strict[None, :, :3, :3]).min(1).values.argmax()
            scene, data = env.slot[0].scene, env.data[0]
            data.qpos[scene.qpos:scene.qpos + 7] = to_qpos(turned[far].numpy()[None])[0]  # the turn farthest from all
            data.qvel[:] = 0.0
            mujoco.mj_forward(env.models[0], data)
            _, _, done, _ = env.step(torch.zeros(2, 6))
            ends[symmetric] = bool(done[0]) and env.episodes[-1]["success"]
        finally:
            env.close()
    assert ends == {False: False, True: True}


def test_starts_already_at_a_reference_are_left_out():
    """A start within 5 cm and 15° of a reference would end its episode a success at once."""
    refs = np.tile(np.eye(4), (2, 1, 1))
    refs[1, :3, 3] = (0.5, 0.0, 0.03)
    near, far = refs[1].copy(), refs[1].copy()
    near[:3, 3] += (0.03, 0.0, 0.0)  # 3 cm aside, unturned
    far[:3, :3] = Rotation.from_euler("x", 40, degrees=True).as_matrix()
    kept = outside(InitialStates(np.stack([near, far]), np.array([0.1, 0.9]), 5), refs)
    np.testing.assert_array_equal(kept.T_world_obj, far[None])
    assert kept.dbar.tolist() == [0.9] and kept.resting == 5


def test_the_goal_conditioned_baseline_shapes_and_succeeds_at_its_target_alone(build, monkeypatch, tmp_path):
    """objective "goal" (CORN's pose reaching): each episode's field holds its one target, its
    reward is the potential on D to it (no soft minimum, no anchor), the actor's `goal` group is
    its pose, and the object on another reference is no success, on the target one is."""
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path / "cache"))
    env = GompEnv(build, 4, seed=3, objective="goal", **CONFIG)
    try:
        refs = env.slot[0].refs
        assert len(refs) > 1 and (env.field.mask.sum(1) == 1).all() and (env.goal >= 0).all()
        targets = env.field.refs[torch.arange(4), torch.from_numpy(env.goal)]
        obs = env.get_observations()
        torch.testing.assert_close(obs["goal"][:, :3], targets[:, :3, 3].float())
        poses0, tcp0 = (torch.from_numpy(x) for x in object_state(env))
        _, reward, _, _ = env.step(torch.tensor([[0.3, 0.0, -0.5, 0.0, 0.0, 0.2]]).repeat(4, 1))
        poses, tcp = (torch.from_numpy(x) for x in object_state(env))
        d_prev, d_now = (pose_distance(T, targets[:, None], env.field.keypoints)[:, 0] for T in (poses0, poses))
        reach = [torch.linalg.vector_norm(t - T[:, :3, 3], dim=1) for t, T in ((tcp0, poses0), (tcp, poses))]
        torch.testing.assert_close(reward, total_reward(reaching_reward(*reach), shaped_reward(d_prev, d_now)).float())
        other = (int(env.goal[0]) + 1) % len(refs)
        for goal, succeeds in ((other, False), (int(env.goal[0]), True)):
            scene, data = env.slot[0].scene, env.data[0]
            data.qpos[scene.qpos:scene.qpos + 7] = to_qpos(env.field.refs[0, goal:goal + 1].numpy())[0]
            data.qvel[:] = 0.0
            mujoco.mj_forward(env.models[0], data)
            env.episodes.clear()
            _, _, done, _ = env.step(torch.zeros(4, 6))
            assert bool(done[0]) == succeeds and (not succeeds or env.episodes[-1]["success"])
            if succeeds:
                assert env.episodes[-1]["goal"] == goal
    finally:
        env.close()


def test_the_nearest_reference_oracle_and_the_ablations_set_the_field(build, monkeypatch, tmp_path):
    """"nearest": the hard minimum without the anchor, over every reference; `references` keeps
    the first G by the build's order; τ = 0 is the hard minimum of the soft-min ablation."""
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path / "cache"))
    nearest = GompEnv(build, 2, seed=3, objective="nearest", **CONFIG)
    first = GompEnv(build, 2, seed=3, references=1, tau=0.0, lam=0.0, **CONFIG)
    try:
        assert (nearest.field.tau, nearest.field.lam) == (0.0, 0.0) and (first.field.tau, first.field.lam) == (0.0, 0.0)
        assert nearest.field.mask.sum(1).tolist() == [len(nearest.slot[0].refs)] * 2 and len(nearest.slot[0].refs) > 1
        assert first.field.mask.sum(1).tolist() == [1, 1]
        np.testing.assert_array_equal(first.field.refs[0, 0, :3, :3].numpy(), nearest.field.refs[0, 0, :3, :3].numpy())
        poses = torch.from_numpy(object_state(nearest)[0])
        D = pose_distance(poses, nearest.field.refs, nearest.field.keypoints, nearest.field.mask)
        torch.testing.assert_close(nearest.field.previous, D.min(-1).values)
        obs = nearest.get_observations()
        torch.testing.assert_close(obs["goal"][:, :3], nearest.field.refs[torch.arange(2), D.argmin(-1), :3, 3].float())
    finally:
        nearest.close()
        first.close()
    with pytest.raises(ValueError, match="objective"):
        GompEnv(build, 1, objective="target", **CONFIG)


def test_every_reference_count_starts_from_the_same_poses(build, monkeypatch, tmp_path):
    """The reference-count ablation changes the field and the success test, not the task: with
    G = 1 the non-graspable starts are those of every reference, and the pushes start beside any
    of the build's references (the same draws as with all of them), not beside the first alone."""
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path / "cache"))
    sets = shards.open(str(build))
    com = SimObject(sets.local_assets("cracker_box")).mesh.center_mass
    drawn = GompEnv(build, 1, seed=3, **CONFIG)
    try:
        starts, refs = drawn.objects[0].initial.T_world_obj, drawn.objects[0].built[0]
    finally:
        drawn.close()
    to_all, to_first = least_rise(starts, refs, com), least_rise(starts, refs[:1], com)
    bound = float(np.median(to_all))
    assert (to_first <= bound).sum() < (to_all <= bound).sum()  # the first reference alone would keep fewer
    every = GompEnv(build, 2, seed=3, max_rise=bound, **CONFIG)
    first = GompEnv(build, 2, seed=3, max_rise=bound, references=1, **CONFIG)
    try:
        np.testing.assert_array_equal(first.objects[0].initial.T_world_obj, every.objects[0].initial.T_world_obj)
        assert len(first.objects[0].initial.T_world_obj) == (to_all <= bound).sum()
        assert len(first.objects[0].refs) == 1 < len(every.objects[0].refs)
    finally:
        every.close()
        first.close()
    pushes = {}
    for G in (None, 1):
        env = GompEnv(build, 2, seed=3, starts="perturbed", references=G, **CONFIG)
        try:
            pushes[G] = np.stack([env._start(env.objects[0])[0] for _ in range(40)])
            refs = env.objects[0].built[0]
        finally:
            env.close()
    np.testing.assert_array_equal(pushes[1], pushes[None])
    up = lambda T: T[..., 2, :3]  # noqa: E731  (the vertical in the object's frame: a push keeps it)
    source = np.linalg.norm(up(pushes[1])[:, None] - up(refs)[None], axis=-1).argmin(1)
    assert {tuple(np.round(up(refs)[i], 3)) for i in source} != {tuple(np.round(up(refs)[0], 3))}


def test_pushes_start_from_an_object_that_lands_graspable_every_time(build, monkeypatch, tmp_path):
    """An object with no non-graspable start (here: none below a reference 1 m down) is left out
    of the task, naming why, but a push of its references needs no such start."""
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path / "cache"))
    with pytest.raises(ValueError, match="at most -1.0 m higher"):
        GompEnv(build, 2, seed=3, max_rise=-1.0, **CONFIG)
    pushes = GompEnv(build, 2, seed=3, max_rise=-1.0, starts="perturbed", **CONFIG)
    try:
        assert [o.object_id for o in pushes.objects] == ["cracker_box"] and not pushes.left_out
        pushes.step(torch.zeros(2, 6))
    finally:
        pushes.close()
