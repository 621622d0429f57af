"""The Franka arm built from its published kinematics: forward kinematics against the DH
convention, limits and masses as compiled, the servos holding a pose, and differential IK
tracking a commanded end-effector motion."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gomp.envs import robot
from gomp.envs.gomp_env import PAPER_TIMESTEP, EnvConfig
from gomp.envs.ik import CARRY, DiffIK
from gomp_data import gripper
from gomp_data.errors import ConfigError


def dh_transform(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    """Craig's modified DH link transform, written out as a matrix (independent of the model)."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([[ct, -st, 0, a], [st * ca, ct * ca, -sa, -sa * d], [st * sa, ct * sa, ca, ca * d], [0, 0, 0, 1]])


def flange_pose(q: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    for (a, d, alpha), theta in zip((*robot.DH, robot.FLANGE), (*q, 0.0)):
        pose = pose @ dh_transform(a, d, alpha, theta)
    return pose


def arm_at_timestep(timestep: float) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    spec.option.timestep = timestep
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1])
    robot.add_panda(spec)
    return spec.compile()


@pytest.fixture(scope="module")
def arm():
    return arm_at_timestep(0.002)


def at(model: mujoco.MjModel, q: np.ndarray) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[:7] = q
    data.ctrl[:7] = q
    mujoco.mj_forward(model, data)
    return data


def tcp(data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    site = data.site(robot.TCP_SITE)
    return site.xpos.copy(), site.xmat.reshape(3, 3).copy()


def test_forward_kinematics_follows_the_dh_convention(arm):
    zero = at(arm, np.zeros(7))
    # Franka's zero pose: the flange 0.088 m forward and 0.926 m up (0.333 + 0.316 + 0.384 − 0.107).
    np.testing.assert_allclose(zero.body("panda_hand").xpos, [0.088, 0.0, 0.926], atol=1e-9)
    hand_yaw = Rotation.from_euler("z", robot.HAND_YAW).as_matrix()
    for q in np.random.default_rng(0).uniform(robot.Q_MIN, robot.Q_MAX, size=(20, 7)):
        data, expected = at(arm, q), flange_pose(q)
        np.testing.assert_allclose(data.body("panda_hand").xpos, expected[:3, 3], atol=1e-9)
        np.testing.assert_allclose(data.body("panda_hand").xmat.reshape(3, 3), expected[:3, :3] @ hand_yaw, atol=1e-9)
        position, rotation = tcp(data)
        np.testing.assert_allclose(position, expected[:3, 3] + gripper.TCP_Z * expected[:3, 2], atol=1e-9)


def test_limits_masses_and_the_ready_pose_as_compiled(arm):
    joints = [arm.joint(name) for name in robot.JOINTS]
    np.testing.assert_allclose([j.range for j in joints], np.stack([robot.Q_MIN, robot.Q_MAX], axis=1), atol=1e-9)
    assert arm.body("panda_link1").mass[0] == pytest.approx(4.970684)
    np.testing.assert_allclose(sum(arm.body(f"panda_link{i}").mass[0] for i in range(1, 8)), 16.062, atol=1e-3)
    position, rotation = tcp(at(arm, robot.READY_Q))
    np.testing.assert_allclose(rotation[:, 2], [0, 0, -1], atol=1e-9)  # the hand points down
    assert 0.25 < position[0] < 0.35 and position[2] > 0.3


def test_the_servos_hold_the_ready_pose_under_gravity(arm):
    data = at(arm, robot.READY_Q)
    start, _ = tcp(data)
    for _ in range(500):
        mujoco.mj_step(arm, data)
    assert np.linalg.norm(tcp(data)[0] - start) < 1e-4
    assert np.abs(data.qpos[:7] - robot.READY_Q).max() < 1e-3


def speed_after_a_counter_turn(timestep: float) -> float:
    """The arm's fastest joint after 1 s with its targets held, having started with the shoulder
    straight (joint 2 at 0: joints 1 and 3 turn about one axis) and those two joints turning
    against each other at 1 rad/s, as a hand commanded where it cannot go sets them."""
    model = arm_at_timestep(timestep)
    q = np.array([0.3, 0.0, -0.3, -2.98, 0.0, 3.0, -0.4])  # the hand low near the base
    data = at(model, q)
    data.qvel[:7] = [1.0, 0, -1.0, 0, 0, 0, 0]
    mujoco.mj_step(model, data, nstep=round(1 / timestep))
    speeds = []
    for _ in range(4):  # the chatter flips sign every step: the largest over a few
        mujoco.mj_step(model, data)
        speeds.append(np.abs(data.qvel[:7]).max())
    return float(max(speeds))


def test_the_servos_settle_at_the_environments_timestep_where_they_chatter_at_the_papers():
    """At the paper's 1/80 s the two joints' saturated torques flip sign every step and keep
    them past Franka's speed limits (measured: 5.5 rad/s); at the environment's step they come
    to rest (`EnvConfig.timestep`)."""
    assert speed_after_a_counter_turn(PAPER_TIMESTEP) > robot.QDOT_MAX[0]
    assert speed_after_a_counter_turn(EnvConfig.timestep) < 0.01


def run(model, data, ik, dpos, drot, periods: int) -> list[np.ndarray]:
    """`periods` control periods (0.1 s, 50 physics steps) of one command; the TCP after each."""
    path = []
    for _ in range(periods):
        data.ctrl[:7] = ik.targets([model], [data], np.array([dpos], dtype=float), np.array([drot], dtype=float))[0]
        for _ in range(50):
            mujoco.mj_step(model, data)
        mujoco.mj_forward(model, data)
        path.append(tcp(data)[0])
    return path


@pytest.mark.parametrize("dpos,drot", [((0.02, 0, 0), (0, 0, 0)), ((0, 0.015, -0.01), (0, 0, 0.03)),
                                       ((0, 0, 0), (0.03, 0, 0)), ((0, 0.02, 0), (0, 0, 0.03))])
def test_ik_tracks_a_commanded_motion(arm, dpos, drot):
    """Fifteen 0.1 s periods of one relative command (the action-scale stage's size): after
    every period the TCP is within 5 mm of the summed command, and it ends within 1° of the
    summed turn (measured: at most 3.8 mm and 0.13°)."""
    data = at(arm, robot.READY_Q)
    ik = DiffIK(arm)
    ik.reset(data)
    start, start_rotation = tcp(data)
    path = run(arm, data, ik, dpos, drot, 15)
    for k, point in enumerate(path, start=1):
        assert np.linalg.norm(point - (start + k * np.array(dpos))) < 0.005
    turned = Rotation.from_matrix(tcp(data)[1] @ start_rotation.T).as_rotvec()
    assert np.degrees(np.linalg.norm(turned - 15 * np.array(drot))) < 1.0


def test_a_blocked_hand_does_not_wind_up_its_target(arm):
    """Pushed into the table for 4 s, the hand leaves it as soon as the command turns upward:
    the target never ran more than a carry and a command ahead, not the 0.8 m commanded."""
    data = at(arm, robot.READY_Q)
    ik = DiffIK(arm)
    ik.reset(data)
    down = run(arm, data, ik, (0, 0, -0.02), (0, 0, 0), 40)
    assert down[-1][2] > 0.0 and abs(down[-1][2] - down[-5][2]) < 0.005  # resting on the table
    assert np.linalg.norm(ik.position[0] - down[-1]) < CARRY[0] + 0.02 + 0.005  # carried, one command, motion since
    up = run(arm, data, ik, (0, 0, 0.02), (0, 0, 0), 5)
    assert up[-1][2] - down[-1][2] > 0.05


def test_a_hand_box_keeps_the_hand_within_it(arm):
    """Commanded 0.6 m along +x from the ready pose in 2 cm steps, a hand with a box stops at its
    face (within the servo's lag), one without goes on past it."""
    data = at(arm, robot.READY_Q)
    start = tcp(data)[0]
    box = (start - 0.3, start + [0.1, 0.3, 0.3])
    ik = DiffIK(arm, box=box)
    ik.reset(data)
    boxed = run(arm, data, ik, (0.02, 0, 0), (0, 0, 0), 30)
    assert np.all(ik.position[0] <= box[1] + 1e-12)
    assert boxed[-1][0] < start[0] + 0.1 + 0.005 and boxed[-1][0] > start[0] + 0.1 - 0.01
    free = at(arm, robot.READY_Q)
    ik = DiffIK(arm)
    ik.reset(free)
    assert run(arm, free, ik, (0.02, 0, 0), (0, 0, 0), 30)[-1][0] > start[0] + 0.2


def tcp_pose(model: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(model)
    data.qpos[[model.joint(name).qposadr[0] for name in robot.JOINTS]] = q
    mujoco.mj_forward(model, data)
    site = model.site(robot.TCP_SITE)
    return np.block([[data.site_xmat[site.id].reshape(3, 3), data.site_xpos[site.id][:, None]], [np.zeros((1, 3)), 1.0]])


def test_a_user_robot_file_takes_the_arms_place(user_robot_file):
    """The file's chain found from its site and renamed, its own arm actuators replaced by the
    project's servos, its mesh read from beside it: the same hand pose as the project's arm."""
    ours, theirs = mujoco.MjSpec(), mujoco.MjSpec()
    robot.add_panda(ours)
    robot.add_robot_file(theirs, user_robot_file, "grip")
    mine, user = ours.compile(), theirs.compile()
    assert user.nmesh == 1 and user.nu == len(robot.JOINTS)
    assert [user.actuator(i).name for i in range(user.nu)] == list(robot.JOINTS)
    np.testing.assert_allclose(user.actuator_gainprm[:, 0], robot.SERVO_KP)
    assert (user.body_gravcomp[user.body("robot/panda_link1").id:] == 1.0).all()
    for q in (robot.READY_Q, robot.READY_Q + 0.3):
        np.testing.assert_allclose(tcp_pose(user, q), tcp_pose(mine, q), atol=1e-5)  # the XML prints 6 digits


def test_a_robot_file_without_the_chain_is_a_clear_error(user_robot_file, tmp_path):
    with pytest.raises(ConfigError, match="no site named 'tcp'"):
        robot.add_robot_file(mujoco.MjSpec(), user_robot_file, "tcp")
    armless = tmp_path / "armless.xml"
    armless.write_text('<mujoco><worldbody><body name="b"><geom size="0.1"/><site name="grip"/></body></worldbody></mujoco>')
    with pytest.raises(ConfigError, match="0 hinge joints between the world and site 'grip'"):
        robot.add_robot_file(mujoco.MjSpec(), armless, "grip")
    garbage = tmp_path / "garbage.xml"
    garbage.write_text("<mujoco><worldbody>")
    with pytest.raises(ConfigError, match="not a MuJoCo model"):
        robot.add_robot_file(mujoco.MjSpec(), garbage, "grip")
