"""The five pick-and-place options as predicates over Kinova3 features.

Every predicate takes a :class:`~retread.skills.features.FeatureView` of one
state ``(F,)`` or a batch ``(N, F)`` and returns a bool / bool array, so the
env loop, the oracle and the planner evaluate the same definition. No MuJoCo
here: these run on recorded features.

The chain is *connected*: TERM of each option implies INIT of the next
(``reach.term == grasp.init``, ``lift.term == carry.init``,
``carry.term == place.init``; ``grasp.term`` is a subset of ``lift.init``).
"""

from __future__ import annotations

import numpy as np

from retread.domains.kinova3.constants import (
    CARRY_MAINTAIN_HEIGHT,
    CARRY_XY,
    CUP_HALF_HEIGHT,
    EE_DOWN_DEG,
    GRASP_DZ,
    GRASP_MAINTAIN_XY,
    GRASP_MAINTAIN_Z,
    GRIPPER_OPEN,
    HELD_OPENING,
    IN_HAND_XY,
    IN_HAND_Z,
    LIFT_HEIGHT,
    NEAR_XY,
    NEAR_Z,
    ON_TABLE_TOL,
    PLACE_MAINTAIN_XY,
    PLACE_XY,
    STANDING_DEG,
    UPRIGHT_DEG,
)
from retread.skills.features import FeatureLayout, FeatureView
from retread.skills.option import OptionSpec

#: the feature holding what the cup holds; the zoo's sample sets store their layout with it under this name
CONTENTS_FEATURE = "context"

LAYOUT = FeatureLayout.of(
    [
        ("ee_pos", 3),
        ("ee_quat", 4),  # (w, x, y, z) of the grip site
        ("gripper", 1),  # opening: 1 open, 0 closed on nothing
        ("cup_pos", 3),  # cup centre
        ("cup_quat", 4),  # (w, x, y, z)
        ("target_pos", 3),  # centre of the target marker (on the table top)
        (CONTENTS_FEATURE, 1),  # the cup's contents: -1 empty, 0 none, 1 full
        ("grasped", 1),  # 1.0 if both finger pads touch the cup (robosuite's grasp check)
        ("table_z", 1),  # table top height
    ]
)

OPTION_NAMES = ("reach", "grasp", "lift", "carry", "place")

#: the carry option's aim: cup bottom this far above the table (a little above LIFT_HEIGHT)
CARRY_HEIGHT = LIFT_HEIGHT + 0.02

_COS_UPRIGHT = np.cos(np.radians(UPRIGHT_DEG))
_COS_STANDING = np.cos(np.radians(STANDING_DEG))
_COS_EE_DOWN = np.cos(np.radians(EE_DOWN_DEG))


# --- geometry on features ----------------------------------------------------


def cup_axis_cos(f: FeatureView) -> np.ndarray:
    """cos of the angle between the cup axis and world up: 1 - 2 (qx^2 + qy^2)."""
    q = f["cup_quat"]
    return 1.0 - 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2)


def quat_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) in (w, x, y, z) order."""
    w, x, y, z = (q[..., i] for i in range(4))
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)  # fmt: skip


def in_hand_pose(f: FeatureView) -> tuple[np.ndarray, np.ndarray]:
    """Where the cup sits in the hand: its centre in the grip-site frame (m, x along the pads' axis, z the
    approach), and its axis's x, y in that frame (0, 0 when it hangs straight along the approach axis, as in the
    calibrated grasp; y is the swing about the pads' axis). The cup's turn about its own axis is left out: it is
    round."""
    ee_mat = quat_mat(np.asarray(f["ee_quat"], dtype=np.float64))
    cup_axis = quat_mat(np.asarray(f["cup_quat"], dtype=np.float64))[..., :, 2]
    offset = np.einsum("...ji,...j->...i", ee_mat, np.asarray(f["cup_pos"]) - np.asarray(f["ee_pos"]))
    axis = np.einsum("...ji,...j->...i", ee_mat, cup_axis)
    return offset, axis[..., :2]


def ee_down_cos(f: FeatureView) -> np.ndarray:
    """cos of the angle between the gripper approach axis (grip site +z) and world down."""
    q = f["ee_quat"]
    return -(1.0 - 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2))


def cup_height(f: FeatureView) -> np.ndarray:
    """Height of the cup bottom above the table top (assuming it is roughly upright)."""
    return f["cup_pos"][..., 2] - CUP_HALF_HEIGHT - f["table_z"]


def grasp_point(f: FeatureView) -> np.ndarray:
    point = np.array(f["cup_pos"], dtype=np.float64, copy=True)
    point[..., 2] += GRASP_DZ
    return point


def ee_to_grasp(f: FeatureView) -> tuple[np.ndarray, np.ndarray]:
    """(horizontal distance of the ee from the cup axis, signed height above the grasp point)."""
    d = f["ee_pos"] - grasp_point(f)
    return np.linalg.norm(d[..., :2], axis=-1), d[..., 2]


def cup_to_target_xy(f: FeatureView) -> np.ndarray:
    return np.linalg.norm(f["cup_pos"][..., :2] - f["target_pos"][..., :2], axis=-1)


def grasped(f: FeatureView) -> np.ndarray:
    return np.asarray(f["grasped"] > 0.5)


def gripper_open(f: FeatureView) -> np.ndarray:
    return np.asarray(f["gripper"] > GRIPPER_OPEN)


def cup_upright(f: FeatureView) -> np.ndarray:
    return np.asarray(cup_axis_cos(f) >= _COS_UPRIGHT)


def cup_standing(f: FeatureView) -> np.ndarray:
    return np.asarray(cup_axis_cos(f) >= _COS_STANDING)


def cup_on_table(f: FeatureView) -> np.ndarray:
    return np.abs(cup_height(f)) <= ON_TABLE_TOL


# --- the symbolic facts (planner abstraction) ----------------------------------


def near(f: FeatureView) -> np.ndarray:
    """Open gripper pointing down around the standing cup, at grasp height."""
    h, dz = ee_to_grasp(f)
    return (
        (h <= NEAR_XY)
        & (np.abs(dz) <= NEAR_Z)
        & (ee_down_cos(f) >= _COS_EE_DOWN)
        & gripper_open(f)
        & ~grasped(f)
        & cup_upright(f)
        & cup_on_table(f)
    )


def holding(f: FeatureView) -> np.ndarray:
    return grasped(f) & (cup_height(f) >= -ON_TABLE_TOL)


def grasped_on_table(f: FeatureView) -> np.ndarray:
    return holding(f) & cup_on_table(f) & cup_upright(f)


def lifted(f: FeatureView) -> np.ndarray:
    return grasped(f) & (cup_height(f) >= LIFT_HEIGHT)


def above_target(f: FeatureView) -> np.ndarray:
    return lifted(f) & (cup_to_target_xy(f) <= CARRY_XY)


def placed(f: FeatureView) -> np.ndarray:
    return ~grasped(f) & gripper_open(f) & cup_upright(f) & cup_on_table(f) & (cup_to_target_xy(f) <= PLACE_XY)


# --- per-option conditions -----------------------------------------------------


def reach_init(f):
    return ~grasped(f) & gripper_open(f) & cup_upright(f) & cup_on_table(f)


def reach_maintain(f):
    """INIT without the gripper (closing it on the way is a mistake to undo, not a lost episode), and the cup standing
    rather than upright: measured in 200 runs of the repaired plan, 5 reaches ended the moment a finger leaned the cup
    16-17 degrees; allowed to go on, 3 of them succeeded (TERM still needs it upright)."""
    return ~grasped(f) & cup_standing(f) & cup_on_table(f)


def grasp_maintain(f):
    """Closing the gripper breaks ``near`` (gripper no longer open): stay around the cup instead, the cup standing (as
    for reach: a closing finger leans it past upright before the other meets it)."""
    h, dz = ee_to_grasp(f)
    return (
        (h <= GRASP_MAINTAIN_XY)
        & (np.abs(dz) <= GRASP_MAINTAIN_Z)
        & cup_standing(f)
        & (np.abs(cup_height(f)) <= GRASP_MAINTAIN_Z)
    )


def in_hand(f: FeatureView) -> np.ndarray:
    """The cup is held: both pads touch it, or the fingers stand closed on it at the grip site. Pad contacts on the
    cup's mesh flicker: measured in 200 runs of the repaired plan, 5 lifts and carries ended on a single step
    without both contacts, the fingers still on the cup (opening 0.45-0.51, cup axis within 1 cm of the grip site)."""
    h, dz = ee_to_grasp(f)
    closed_on_cup = (f["gripper"] >= HELD_OPENING) & ~gripper_open(f) & (h <= IN_HAND_XY) & (np.abs(dz) <= IN_HAND_Z)
    return grasped(f) | closed_on_cup


def lift_maintain(f):
    """Keep hold of the cup while it rises (it leaves the table, so no table condition)."""
    return in_hand(f) & (cup_height(f) >= -ON_TABLE_TOL)


def carry_maintain(f):
    """Keep hold of the cup, well clear of the table. INIT (``lifted``) would do it at the boundary lift's TERM stops
    on: measured in the repaired chain, 11 of 53 carries failed 2-5 steps in, the cup held, dipped 1-7 mm below
    LIFT_HEIGHT as the arm turned from rising to carrying."""
    return in_hand(f) & (cup_height(f) >= CARRY_MAINTAIN_HEIGHT)


def place_maintain(f):
    """Descending and releasing break ``above_target`` (not lifted, not grasped): stay near the target."""
    return cup_to_target_xy(f) <= PLACE_MAINTAIN_XY


def set_down(f):
    """Place's training constraint: hold the cup until it is on the table. Trained without it, every Kinova3 place
    let go ~10 cm up and dropped the cup, which landed upright about 4 times in 5 and was then often knocked
    over by the fingers; a penalty on the tipping alone, 5-20 steps after the release, did not unlearn it."""
    return grasped(f) | cup_on_table(f)


# --- shaping distances (paper eq. 2: reward = -tanh(dist)^2) ----------------


def ee_to_grasp_distance(f):
    return np.linalg.norm(f["ee_pos"] - grasp_point(f), axis=-1)


#: in reach's shaping a closed gripper counts like 5 cm, a horizontal one like 10 cm (TERM needs open, pointing down)
GRIPPER_SHAPING = 0.05
TILT_SHAPING = 0.10


#: reach's shaping funnels the approach from above: the grip site should be this much higher above the
#: grasp point per metre it is still away horizontally (45 degrees). A straight line to the grasp point
#: sweeps the open fingers into the cup's side or the table: measured, those ended 8 of 12 episodes.
APPROACH_SLOPE = 1.0


def reach_distance(f):
    """To the grasp point down a cone from above, plus how far the gripper is from open and from pointing down."""
    h, dz = ee_to_grasp(f)
    return (
        np.sqrt(h**2 + (dz - APPROACH_SLOPE * h) ** 2)
        + GRIPPER_SHAPING * np.clip(1.0 - f["gripper"], 0.0, 1.0)
        + TILT_SHAPING * (1.0 - np.clip(ee_down_cos(f), 0.0, 1.0))
    )


def lift_distance(f):
    return np.maximum(LIFT_HEIGHT - cup_height(f), 0.0)


def carry_point(f) -> np.ndarray:
    point = np.array(f["target_pos"], dtype=np.float64, copy=True)
    point[..., 2] = f["table_z"] + CUP_HALF_HEIGHT + CARRY_HEIGHT
    return point


def carry_distance(f):
    return np.linalg.norm(f["cup_pos"] - carry_point(f), axis=-1)


def place_point(f) -> np.ndarray:
    point = np.array(f["target_pos"], dtype=np.float64, copy=True)
    point[..., 2] = f["table_z"] + CUP_HALF_HEIGHT
    return point


def place_distance(f):
    return np.linalg.norm(f["cup_pos"] - place_point(f), axis=-1)


# Reward shaping (see OptionSpec): tanh(2 d)^2 keeps slope out to ~0.5 m; a potential-based
# progress term of 10 per metre rewards every step toward the goal.
SHAPING_SCALE = 2.0
PROGRESS_WEIGHT = 10.0

SPECS: dict[str, OptionSpec] = {
    "reach": OptionSpec(
        name="reach",
        params=("cup",),
        init=reach_init,
        term=near,
        distance=reach_distance,
        horizon=150,
        shaping_scale=SHAPING_SCALE,
        progress_weight=PROGRESS_WEIGHT,
        maintain=reach_maintain,
        description="move the open gripper, pointing down, around the standing cup at grasp height",
    ),
    "grasp": OptionSpec(
        name="grasp",
        params=("cup",),
        init=near,
        term=grasped_on_table,
        distance=ee_to_grasp_distance,
        horizon=100,
        shaping_scale=SHAPING_SCALE,
        progress_weight=PROGRESS_WEIGHT,
        maintain=grasp_maintain,
        description="close the gripper on the cup without moving it off the table",
    ),
    "lift": OptionSpec(
        name="lift",
        params=("cup",),
        init=holding,
        term=lifted,
        distance=lift_distance,
        horizon=100,
        shaping_scale=SHAPING_SCALE,
        progress_weight=PROGRESS_WEIGHT,
        maintain=lift_maintain,
        description=f"raise the held cup until its bottom is {LIFT_HEIGHT:.2f} m above the table",
    ),
    "carry": OptionSpec(
        name="carry",
        params=("cup", "target"),
        init=lifted,
        term=above_target,
        distance=carry_distance,
        horizon=200,
        shaping_scale=SHAPING_SCALE,
        progress_weight=PROGRESS_WEIGHT,
        maintain=carry_maintain,
        description=f"carry the lifted cup until it is within {CARRY_XY:.2f} m above the target",
    ),
    "place": OptionSpec(
        name="place",
        params=("cup", "target"),
        init=above_target,
        term=placed,
        distance=place_distance,
        horizon=150,
        shaping_scale=SHAPING_SCALE,
        progress_weight=PROGRESS_WEIGHT,
        maintain=place_maintain,
        training_constraint=set_down,
        description=f"set the cup down upright within {PLACE_XY:.2f} m of the target and let go",
    ),
}


def facts(features) -> dict[str, bool]:
    f = LAYOUT.view(np.asarray(features, dtype=np.float64))
    return {
        # a held cup is near the hand: near() itself is reach's TERM (open gripper around a free cup), but the
        # planner's facts need holding => near, else a replan from a held cup finds the facts inconsistent
        "near": bool(near(f) | holding(f)),
        "holding": bool(holding(f)),
        "lifted": bool(lifted(f)),
        "above_target": bool(above_target(f)),
        "placed": bool(placed(f)),
    }
