"""The kinematic world's dimensions and thresholds, shared by the simulator, the predicates and the stagers
(metres, radians; table top at z = 0)."""

from __future__ import annotations

import math

PI = math.pi
TWO_PI = 2.0 * math.pi

# --- world constants --------------------------------------------------------

TABLE_HALF = 0.4  # table x, y in [-TABLE_HALF, TABLE_HALF]
TABLE_Z = 0.0
WORKSPACE_XY = 0.6
WORKSPACE_Z_MAX = 0.5
MOVE_STEP = 0.02  # metres per step at |a| = 1
YAW_STEP = 0.2  # radians per step at |a| = 1
GRIP_RATE = 0.34  # opening change per step
CUP_RADIUS = 0.03
CUP_HEIGHT = 0.09
GRASP_CLOSE = 0.3  # fingers close on the cup when g drops below this
RELEASE_OPEN = 0.5  # a held cup is released when g rises above this
CLOSED = 0.5  # g below this counts as a closed gripper (pushes things)
GRASP_RADIUS = 0.025
GRASP_DZ = (0.02, 0.07)
GRASP_YAW_TOL = 0.25
PUSH_RADIUS = 0.045
PUSH_MIN_MOVE = 0.005  # a step moving less than this does not push
TABLE_CONTACT_Z = 0.01
SAFE_DROP = 0.03
ON_TABLE = 0.005  # cup_z below this: on the table
LIFTED = 0.10
NEAR_RADIUS = 0.02
NEAR_DZ = (0.025, 0.065)
GRIPPER_SHAPING = 0.05  # a closed gripper counts like 5 cm of distance in reach's shaping
GRASP_HEIGHT = 0.045  # where reach/grasp aim above the cup bottom
ABOVE_TARGET = 0.03
PLACED_RADIUS = 0.04
PLACE_YAW_TOL = 0.25
PLACE_CORRIDOR = 0.08
TARGET_HALF = 0.35  # targets keep the cup fully on the table
CUP_SCENE_HALF = 0.25
MIN_CUP_TARGET = 0.15
DEFAULT_GRIPPER = (0.0, 0.0, 0.3)
