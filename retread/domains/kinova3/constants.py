"""Scene dimensions and thresholds shared by the scene, the predicates and the stagers.

Pure numbers (no MuJoCo import), so the option predicates can be evaluated on
recorded features without loading the simulator.
"""

from __future__ import annotations

import numpy as np

# --- scene (metres, kilograms) ---------------------------------------------

TABLE_FULL_SIZE = (0.8, 0.8, 0.05)
TABLE_OFFSET = (0.0, 0.0, 0.8)  # centre of the table top; z is the table top height
TABLE_HALF_X = TABLE_FULL_SIZE[0] / 2
TABLE_HALF_Y = TABLE_FULL_SIZE[1] / 2

CUP_RADIUS = 0.03
CUP_HALF_HEIGHT = 0.045  # the cup is 9 cm tall; cup_pos is its centre
TARGET_RADIUS = 0.045
TARGET_HALF_HEIGHT = 0.001

#: OSC output per step at |action| = 1: 5 cm (robosuite's default) and 0.1 rad. Robosuite's default 0.5 rad
#: lets random exploration flip the gripper upwards within a few steps, and no option needs to turn fast.
OSC_MAX_TRANSLATION = 0.05
OSC_MAX_ROTATION = 0.1

#: what the cup holds (the paper's "context", V.A): -1 empty, 0 none, 1 full
CUP_CONTENTS = (-1, 0, 1)
CUP_MASS = {-1: 0.10, 0: 0.15, 1: 0.30}
#: tilt of the cup axis from vertical that counts as "tipped" (a full cup spills sooner)
TIPPED_DEG = {-1: 60.0, 0: 60.0, 1: 45.0}

#: where cup and target are placed, relative to the table centre
PLACEMENT_X = (-0.12, 0.12)
PLACEMENT_Y = (-0.20, 0.20)
MIN_SEPARATION = 0.15

#: paper: "the cup could not be more than 0.4 m away from the edges of the table"
OFF_TABLE_MARGIN = 0.4

CONTROL_FREQ = 20

# --- gripper ---------------------------------------------------------------

#: Robotiq 85 ``finger_joint`` angle when fully open / closed on nothing (measured)
FINGER_OPEN_Q = -0.027
FINGER_CLOSED_Q = 0.52

#: top-down gripper orientation of the grip site at the robot's default pose (site x = world y,
#: site y = world x, site z = world -z); used as the reference hemisphere for ee_quat
EE_DOWN_MAT = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
EE_DOWN_QUAT = np.array([0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0])  # (w, x, y, z)

#: relative vectors in the observation are in decimetres (metres x 10)
REL_SCALE = 10.0
#: the observation's parts, in the order every scene's simulator concatenates them (Kinova3Base)
OBSERVATION = {
    "joint_sin": slice(0, 7), "joint_cos": slice(7, 14), "joint_vel": slice(14, 21), "ee_pos": slice(21, 24),
    "ee_quat": slice(24, 28), "finger_pos": slice(28, 34), "finger_vel": slice(34, 40), "table": slice(40, 43),
    "target": slice(43, 46), "object": slice(46, 49), "contents": slice(49, 50), "ee_to_object": slice(50, 53),
    "object_to_target": slice(53, 56), "object_up": slice(56, 59),
}

# --- option thresholds -----------------------------------------------------

GRIPPER_OPEN = 0.85  # opening above this counts as open (a held cup leaves it near 0.5)
GRASP_DZ = 0.0  # the grasp point is the cup centre (+ this along world z)
NEAR_XY = 0.02  # reach TERM: ee within this horizontally of the cup axis
NEAR_Z = 0.015  # ... and within this vertically of the grasp point
EE_DOWN_DEG = 30.0  # reach TERM: gripper approach axis within this of straight down
UPRIGHT_DEG = 15.0  # "upright": cup axis within this of vertical
#: "standing": a cup a finger leans past UPRIGHT_DEG, within this of vertical, rights itself when the finger moves on
STANDING_DEG = 30.0
ON_TABLE_TOL = 0.015  # "on the table": cup bottom within this of the table top
LIFT_HEIGHT = 0.10  # lifted: cup bottom at least this above the table top
CARRY_XY = 0.03  # carry TERM: cup within this of the target horizontally
PLACE_XY = 0.04  # place TERM: cup on the table within this of the target
PLACE_MAINTAIN_XY = 0.10  # place may not drift further than this from the target
CARRY_MAINTAIN_HEIGHT = 0.05  # carry may not let the held cup sink below this above the table (half LIFT_HEIGHT)
#: fingers closed on the cup stop at about half open (on nothing they close to 0); a cup within this of the grip
#: site between fingers at least this open is in the hand even when a pad's contact flickers off for a step
HELD_OPENING = 0.3
IN_HAND_XY = 0.02
IN_HAND_Z = 0.02
GRASP_MAINTAIN_XY = 0.04
GRASP_MAINTAIN_Z = 0.03

# --- door scene --------------------------------------------------------------

#: robosuite's Door task builds its DoorObject with these (hinge frictionloss, hinge damping)
DOOR_FRICTION = 0.0
DOOR_DAMPING = 0.1
#: where the door's root body is placed, relative to the table centre, and its yaw: robosuite's Door
#: (x -0.13 ... -0.11, y -0.36 ... -0.34 from here, yaw -pi/2 - 0.25 ... -pi/2), widened to +-5 cm, +-3 cm, 0.4 rad
DOOR_X = (-0.17, -0.07)
DOOR_Y = (-0.38, -0.32)
DOOR_YAW = (-np.pi / 2 - 0.3, -np.pi / 2 + 0.1)

#: the grasp point is robosuite's ``handle`` site: this far along the lever from its pivot, and this far
#: out from the pivot along the door's outward normal (the lever is 15 x 3 x 4 cm, 6.5 cm out of the panel)
LEVER_RADIUS = 0.125
LEVER_OUT = 0.10
#: the lever's pivot is this far from the hinge axis along the panel; the lever points toward the hinge
HINGE_TO_PIVOT = 0.43
#: horizontal distance from the hinge axis to the grasp point
HANDLE_HINGE_RADIUS = float(np.hypot(HINGE_TO_PIVOT - LEVER_RADIUS, LEVER_OUT))

HINGE_OPEN = 0.3  # robosuite's success: hinge_qpos > 0.3 (it stops at 0.4)
#: the latch tip clears the frame post once the door is open this far, whatever the latch angle (measured)
HINGE_CLEAR = 0.2
LATCH_UNLOCKED = 1.25  # the door opens with the lever turned down at least this far (measured: shut up to 1.15)
LATCH_TURNED = 1.35  # turn TERM: a margin above LATCH_UNLOCKED

# front grasp (gripper pointing into the door, fingers closing across the lever's 4 cm height)
NEAR_ALONG = 0.015  # reach TERM: grip site within this of the grasp point along the lever
NEAR_ACROSS = 0.01  # ... across it (its height)
NEAR_DEPTH = 0.015  # ... and along the door normal
FRONT_DEG = 20.0  # approach axis within this of the door's inward normal, closing axis within this of the lever's height
HANDLE_MAINTAIN = 0.03  # grasp may not move the hand further than this from the grasp point on any lever axis
