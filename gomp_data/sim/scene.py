"""Scene composition: an object's MJCF (its collision hulls carry the mass, from `assets`) with
the table plane or the free-floating Panda hand, as MjSpec edits so that a caller can add more
(the manipulation environment adds the arm) before compiling once."""

from __future__ import annotations

from pathlib import Path

import mujoco

from gomp_data import gripper

TABLE = "table"
"""Name of the table plane geom (z = 0)."""
FINGER_JOINTS = ("finger_left", "finger_right")
STIFF_SOLREF = (0.004, 1.0)
"""Contact and limit time constant 2·timestep: MuJoCo's default (0.02 s) lets a 70 N finger
sink centimetres into the object."""
FINGER_ARMATURE = 0.1
"""kg reflected through the finger gearing; a bare 20 g finger makes soft constraints softer."""


def object_spec(object_xml: str | Path, timestep: float) -> mujoco.MjSpec:
    """The object's MJCF with elliptic friction cones (pyramidal ones let boxes creep)."""
    spec = mujoco.MjSpec.from_file(str(object_xml))
    spec.option.timestep = timestep
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    return spec


def collision_geoms(spec: mujoco.MjSpec) -> list:
    """The geoms that collide (the object's hulls; its visual geom has contype 0)."""
    return [g for g in spec.geoms if g.contype and g.name != TABLE]


def add_table(spec: mujoco.MjSpec, friction: float) -> None:
    """The table top, a plane at z = 0, with torsional friction (condim 4) on it and the hulls."""
    spec.worldbody.add_geom(name=TABLE, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1],
                            friction=[friction, 0.005, 0.0001], condim=4)
    for geom in collision_geoms(spec):
        geom.condim = 4


def add_hand(spec: mujoco.MjSpec, finger_friction: float, grip_force: float = gripper.GRIP_FORCE) -> None:
    """The hand as a free body welded to a mocap target `hand_target`, with two force-limited
    slide fingers (`finger_left`, `finger_right`, actuators of the same names) that move together
    as the Panda's one mechanism drives them; the arm carries the hand's weight (gravcomp)."""
    world = spec.worldbody
    world.add_body(name="hand_target", mocap=True)
    hand = world.add_body(name="hand", gravcomp=1.0)
    hand.add_freejoint(name="hand_free")
    palm, left, right = gripper.collision_boxes(gripper.MAX_OPENING)
    hand.add_geom(name="palm", type=mujoco.mjtGeom.mjGEOM_BOX, size=[s / 2 for s in palm.size], pos=palm.centre,
                  mass=gripper.MASS - 0.04)
    for name, box, sign in ((FINGER_JOINTS[0], left, 1.0), (FINGER_JOINTS[1], right, -1.0)):
        body = hand.add_body(name=name, pos=[0, 0, 0], gravcomp=1.0)
        body.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[sign, 0, 0], range=[-gripper.MAX_OPENING / 2, 0],
                       limited=mujoco.mjtLimited.mjLIMITED_TRUE, damping=2.0, armature=FINGER_ARMATURE,
                       solref_limit=list(STIFF_SOLREF))
        body.add_geom(name=f"{name}_pad", type=mujoco.mjtGeom.mjGEOM_BOX, size=[s / 2 for s in box.size], pos=box.centre,
                      mass=0.02, friction=[finger_friction, 0.005, 0.0001], condim=4, solref=list(STIFF_SOLREF))
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=10 * grip_force / (gripper.MAX_OPENING / 2))
        act.forcerange = [-grip_force, grip_force]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-gripper.MAX_OPENING / 2, 0]
    spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=FINGER_JOINTS[0], name2=FINGER_JOINTS[1],
                      objtype=mujoco.mjtObj.mjOBJ_JOINT, data=[0, 1, 0, 0, 0] + [0] * 7, solref=list(STIFF_SOLREF))
    spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name1="hand", name2="hand_target", objtype=mujoco.mjtObj.mjOBJ_BODY,
                      solref=list(STIFF_SOLREF))
