"""Reference poses: grasps inverted under a fixed top-down gripper, settled in MuJoCo, selected."""
