"""The simulations the project shares (MuJoCo), public for the training package: scene
composition (object MJCF with the table or the hand), settling and random drops, the grasp
trial and the top-down re-grasp. `gomp` builds on these and on the library's other public
modules only (`tests/test_layering.py` lists them and enforces it)."""

from gomp_data.sim.objects import SimObject
from gomp_data.sim.regrasp import CLEARANCE, RegraspParams, TopDownRegrasp, lowest_gripper_point, nearest_top_down
from gomp_data.sim.scene import TABLE, add_hand, add_table, object_spec
from gomp_data.sim.settle import TABLE_PENETRATION, SettleParams, Settled, Settler, lowest_points, rest_on_table
from gomp_data.sim.threads import thread_data
from gomp_data.sim.trial import GraspTrial, TrialParams, TrialResults

__all__ = ["CLEARANCE", "GraspTrial", "RegraspParams", "SettleParams", "Settled", "Settler", "SimObject", "TABLE",
           "TopDownRegrasp", "TrialParams", "TrialResults", "add_hand", "add_table", "lowest_gripper_point",
           "lowest_points", "nearest_top_down", "object_spec", "rest_on_table", "TABLE_PENETRATION", "thread_data"]
