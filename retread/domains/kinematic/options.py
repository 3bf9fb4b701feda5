"""The five pick-and-place options as predicates over kinematic features.

Predicates are written once over feature columns: for one feature vector the
columns are Python floats (fast inside the env loop), for an ``(..., F)`` batch
they are numpy arrays (vectorised in the oracle); both return the same values.
"""

from __future__ import annotations

import numpy as np

from retread.domains.kinematic.constants import (
    ABOVE_TARGET,
    GRASP_HEIGHT,
    GRASP_YAW_TOL,
    GRIPPER_SHAPING,
    LIFTED,
    NEAR_DZ,
    NEAR_RADIUS,
    ON_TABLE,
    PI,
    PLACED_RADIUS,
    PLACE_CORRIDOR,
    PLACE_YAW_TOL,
)
from retread.skills.features import FeatureLayout, FeatureView
from retread.skills.option import OptionSpec

#: the feature holding what the cup holds; the zoo's sample sets store their layout with it under this name
CONTENTS_FEATURE = "context"

LAYOUT = FeatureLayout.of(
    [
        ("ee_pos", 3),
        ("ee_quat", 4),
        ("gripper", 1),
        ("cup_pos", 3),
        ("cup_quat", 4),
        ("target_pos", 3),
        (CONTENTS_FEATURE, 1),  # the cup's contents: -1 empty, 0 none, 1 full
        ("grasped", 1),
        ("table_z", 1),
        ("cup_target_yaw", 1),
        ("ee_cup_yaw", 1),
        ("tipped", 1),
    ]
)

EE_X = LAYOUT.slice("ee_pos").start
EE_Y, EE_Z = EE_X + 1, EE_X + 2
GRIPPER = LAYOUT.slice("gripper").start
CUP_X = LAYOUT.slice("cup_pos").start
CUP_Y, CUP_Z = CUP_X + 1, CUP_X + 2
TARGET_X = LAYOUT.slice("target_pos").start
TARGET_Y, TARGET_Z = TARGET_X + 1, TARGET_X + 2
GRASPED = LAYOUT.slice("grasped").start
CUP_TARGET_YAW = LAYOUT.slice("cup_target_yaw").start
EE_CUP_YAW = LAYOUT.slice("ee_cup_yaw").start
TIPPED = LAYOUT.slice("tipped").start
CONTENTS = LAYOUT.slice(CONTENTS_FEATURE).start

OPTION_NAMES = ("reach", "grasp", "lift", "carry", "place")


# --- predicates over feature columns ----------------------------------------


def _cols(f):
    """Feature columns: Python floats for one vector, numpy arrays (column views) for a batch."""
    a = f.array if isinstance(f, FeatureView) else np.asarray(f, dtype=np.float64)
    return a.tolist() if a.ndim == 1 else np.moveaxis(a, -1, 0)


def _hdist(v, i, j):
    dx = v[i] - v[j]
    dy = v[i + 1] - v[j + 1]
    return (dx * dx + dy * dy) ** 0.5


def _relu(x):
    return x * (x > 0)


def _near(v):
    dz = v[EE_Z] - v[CUP_Z]
    return (
        (_hdist(v, EE_X, CUP_X) < NEAR_RADIUS)
        & (dz >= NEAR_DZ[0])
        & (dz <= NEAR_DZ[1])
        & (v[GRIPPER] > 0.5)
        & (v[GRASPED] < 0.5)
    )


def _lifted(v):
    return (v[GRASPED] > 0.5) & (v[CUP_Z] >= LIFTED)


def _above_target(v):
    return _lifted(v) & (_hdist(v, CUP_X, TARGET_X) < ABOVE_TARGET)


def _placed(v):
    return (
        (v[GRASPED] < 0.5)
        & (v[CUP_Z] < ON_TABLE)
        & (v[TIPPED] < 0.5)
        & (_hdist(v, CUP_X, TARGET_X) < PLACED_RADIUS)
        & (v[CUP_TARGET_YAW] < PLACE_YAW_TOL)
        & (v[GRIPPER] > 0.5)
    )


def _ee_to_grasp_point(v):
    dx = v[EE_X] - v[CUP_X]
    dy = v[EE_Y] - v[CUP_Y]
    dz = v[EE_Z] - v[CUP_Z] - GRASP_HEIGHT
    return (dx * dx + dy * dy + dz * dz) ** 0.5


def reach_init(f):
    v = _cols(f)
    return (v[GRASPED] < 0.5) & (v[GRIPPER] > 0.5) & (v[TIPPED] < 0.5) & (v[CUP_Z] < ON_TABLE)


def reach_maintain(f):
    """INIT without the gripper: closing it on the way is a mistake to undo, not a lost episode."""
    v = _cols(f)
    return (v[GRASPED] < 0.5) & (v[TIPPED] < 0.5) & (v[CUP_Z] < ON_TABLE)


def near(f):
    return _near(_cols(f))


def reach_distance(f):
    """To the grasp point, plus how far the gripper is from open (TERM needs it open)."""
    v = _cols(f)
    return _ee_to_grasp_point(v) + GRIPPER_SHAPING * (1.0 - v[GRIPPER])


def grasp_term(f):
    v = _cols(f)
    return (v[GRASPED] > 0.5) & (v[CUP_Z] < ON_TABLE)


def grasp_maintain(f):
    v = _cols(f)
    return (v[TIPPED] < 0.5) & ((v[GRASPED] > 0.5) | (_hdist(v, EE_X, CUP_X) < 0.03))


def grasp_distance(f):
    """To the grasp point, aligned with the handle, then closed.

    Closing counts only once the fingers are aligned (closing misaligned tips the cup over):
    otherwise shaping would pay a grasp trained from reach's real, misaligned end states (the
    Origin adapter) for closing at once. From grasp's own pre-aligned origin this changes nothing."""
    v = _cols(f)
    aligned = v[EE_CUP_YAW] < GRASP_YAW_TOL
    open_part = 1.0 - (1.0 - v[GRIPPER]) * aligned
    return _ee_to_grasp_point(v) + v[EE_CUP_YAW] / PI + open_part * (v[GRASPED] < 0.5)


def holding(f):
    return _cols(f)[GRASPED] > 0.5


def lifted(f):
    return _lifted(_cols(f))


def lift_distance(f):
    return _relu(LIFTED + 0.02 - _cols(f)[CUP_Z])


def above_target(f):
    return _above_target(_cols(f))


def carry_distance(f):
    """Horizontal only: carry's trainer starts it well above the LIFTED bound, so height never mattered to it."""
    v = _cols(f)
    return _hdist(v, CUP_X, TARGET_X)


def placed(f):
    return _placed(_cols(f))


def place_maintain(f):
    v = _cols(f)
    return (v[TIPPED] < 0.5) & (_hdist(v, CUP_X, TARGET_X) < PLACE_CORRIDOR)


def place_distance(f):
    v = _cols(f)
    dx = v[CUP_X] - v[TARGET_X]
    dy = v[CUP_Y] - v[TARGET_Y]
    dz = v[CUP_Z] - v[TARGET_Z]
    return (dx * dx + dy * dy + dz * dz) ** 0.5 + v[CUP_TARGET_YAW] / PI


GRASP_HORIZON = 30
#: place's trainer sized its time budget for its own starts, about twice the 5-8 steps they need from just
#: above the target; carry, which ignores height, leaves the cup up to 0.47 m high, 13-26 steps from placed
PLACE_HORIZON = 15

# metres -> the range where tanh has slope: 0.1 m of error costs tanh(0.2)^2 = 0.04 per step
SHAPING_SCALE = 2.0
# potential-based progress: a full 2 cm step toward the goal earns 0.2
PROGRESS_WEIGHT = 10.0

SPECS = {
    "reach": OptionSpec(
        "reach", ("cup",), init=reach_init, term=near, distance=reach_distance, horizon=60, shaping_scale=SHAPING_SCALE, progress_weight=PROGRESS_WEIGHT,
        maintain=reach_maintain,
        description="move the open gripper to the grasp point of the upright cup (yaw ignored)",
    ),
    "grasp": OptionSpec(
        "grasp", ("cup",), init=near, term=grasp_term, distance=grasp_distance, horizon=GRASP_HORIZON, shaping_scale=SHAPING_SCALE, progress_weight=PROGRESS_WEIGHT,
        maintain=grasp_maintain, description="close the fingers on the cup (yaw must match the handle)",
    ),
    "lift": OptionSpec(
        "lift", ("cup",), init=holding, term=lifted, distance=lift_distance, horizon=30, shaping_scale=SHAPING_SCALE, progress_weight=PROGRESS_WEIGHT,
        maintain=holding, description="raise the held cup to 0.10 m",
    ),
    "carry": OptionSpec(
        "carry", ("cup", "target"), init=lifted, term=above_target, distance=carry_distance, horizon=60, shaping_scale=SHAPING_SCALE, progress_weight=PROGRESS_WEIGHT,
        description="move the lifted cup over the target",
    ),
    "place": OptionSpec(
        "place", ("cup", "target"), init=above_target, term=placed, distance=place_distance, horizon=PLACE_HORIZON, shaping_scale=SHAPING_SCALE, progress_weight=PROGRESS_WEIGHT,
        maintain=place_maintain, description="set the cup down on the target slot, handle aligned, and let go",
    ),
}  # fmt: skip

FACTS = {"near": near, "holding": holding, "lifted": lifted, "above_target": above_target, "placed": placed}
