"""The door-opening options as predicates over Kinova3 door features: reach, grasp, turn, pull.

``reach(handle)`` and ``grasp(handle)`` are the pick-and-place options' schemas
with the handle in the cup's role (the planner's ``open_door`` task calls them
so); what "near" means changes with the object: over a standing cup it is a
top-down hand, at a door lever a *front grasp* -- the gripper pointing into the
door, fingers closing across the lever's 4 cm height. (A top-down grasp also
holds the lever, but the wrist and forearm then sweep the panel and the frame
while turning.) ``turn(handle)`` turns the held lever down until the latch is
free, ``pull(door)`` swings the unlatched door open.

As in :mod:`.options`, every predicate takes a feature view of one state or
of a batch, with no MuJoCo here. The chain is connected: ``reach.term ==
grasp.init``, ``grasp.term == turn.init``, ``turn.term == pull.init``.

Frames: ``n`` is the door's outward normal (toward the robot), ``u`` the
lever's direction (from the pivot to its tip, pointing at the hinge when the
lever is level; turning it down by ``latch`` rad tilts it below the
horizontal), ``v`` the lever's height axis (up when level). The latch joint
turns about ``-n``.
"""

from __future__ import annotations

import numpy as np

from retread.domains.kinova3.constants import (
    FRONT_DEG,
    HANDLE_HINGE_RADIUS,
    HANDLE_MAINTAIN,
    HINGE_CLEAR,
    HINGE_OPEN,
    LATCH_TURNED,
    LATCH_UNLOCKED,
    LEVER_RADIUS,
    NEAR_ACROSS,
    NEAR_ALONG,
    NEAR_DEPTH,
)
from retread.domains.kinova3.options import (
    APPROACH_SLOPE,
    GRIPPER_SHAPING,
    PROGRESS_WEIGHT,
    SHAPING_SCALE,
    TILT_SHAPING,
    grasped,
    gripper_open,
)
from retread.skills.features import FeatureLayout, FeatureView
from retread.skills.option import OptionSpec

LAYOUT = FeatureLayout.of(
    [
        ("ee_pos", 3),
        ("ee_quat", 4),  # (w, x, y, z) of the grip site
        ("gripper", 1),  # opening: 1 open, 0 closed on nothing
        ("handle_pos", 3),  # the grasp point on the lever (robosuite's handle site)
        ("door_yaw", 1),  # yaw of the closed door's outward normal (the placement)
        ("hinge", 1),  # hinge angle, rad: 0 shut, robosuite's success above 0.3, stop at 0.4
        ("latch", 1),  # lever angle, rad: 0 level, positive turned down; the latch is free from ~1.25
        ("grasped", 1),  # 1.0 if both finger pads touch the lever
        ("table_z", 1),  # table top height
    ]
)

OPTION_NAMES = ("reach", "grasp", "turn", "pull")

_COS_FRONT = np.cos(np.radians(FRONT_DEG))
#: turn's and pull's progress weight: their distances are a few cm of arc, the cup options' tens of cm
ARC_PROGRESS_WEIGHT = 3 * PROGRESS_WEIGHT


# --- geometry on features ----------------------------------------------------


def door_normal(f: FeatureView) -> np.ndarray:
    """The panel's outward normal now (it turns with the hinge)."""
    yaw = f["door_yaw"] + f["hinge"]
    return np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=-1)


def lever_axes(f: FeatureView) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u along the lever, v across it, n out of the door), each (..., 3)."""
    n = door_normal(f)
    level = np.stack([-n[..., 1], n[..., 0], np.zeros_like(n[..., 0])], axis=-1)  # u when the lever is level
    up = np.zeros_like(n)
    up[..., 2] = 1.0
    c, s = np.cos(f["latch"])[..., None], np.sin(f["latch"])[..., None]
    return level * c - up * s, up * c + level * s, n


def ee_axes(f: FeatureView) -> tuple[np.ndarray, np.ndarray]:
    """(closing axis, approach axis) of the grip site: its x and z columns."""
    w, x, y, z = (f["ee_quat"][..., i] for i in range(4))
    closing = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], axis=-1)
    approach = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)
    return closing, approach


def front_grasp_orientation(v: np.ndarray, n: np.ndarray) -> np.ndarray:
    """The grip site's orientation (columns: site x, y, z) in a front grasp of a lever with height axis ``v`` in a
    door with outward normal ``n``: closing axis along ``v``, approach axis into the door."""
    return np.column_stack([v, np.cross(-n, v), -n])


def hand_in_lever_frame(f: FeatureView) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grip site relative to the grasp point: (along the lever, across it, out of the door)."""
    u, v, n = lever_axes(f)
    d = f["ee_pos"] - f["handle_pos"]
    return np.sum(d * u, axis=-1), np.sum(d * v, axis=-1), np.sum(d * n, axis=-1)


def front_cos(f: FeatureView) -> tuple[np.ndarray, np.ndarray]:
    """(cos of the approach axis to the inward normal, |cos| of the closing axis to the lever's height axis)."""
    _, v, n = lever_axes(f)
    closing, approach = ee_axes(f)
    return -np.sum(approach * n, axis=-1), np.abs(np.sum(closing * v, axis=-1))


def door_open(f: FeatureView) -> np.ndarray:
    return np.asarray(f["hinge"] > HINGE_OPEN)


# --- the symbolic facts (planner abstraction) ----------------------------------


def near(f: FeatureView) -> np.ndarray:
    """Open gripper in a front grasp around the lever's grasp point, door not yet open."""
    along, across, depth = hand_in_lever_frame(f)
    approach, roll = front_cos(f)
    return (
        (np.abs(along) <= NEAR_ALONG)
        & (np.abs(across) <= NEAR_ACROSS)
        & (np.abs(depth) <= NEAR_DEPTH)
        & (approach >= _COS_FRONT)
        & (roll >= _COS_FRONT)
        & gripper_open(f)
        & ~grasped(f)
        & ~door_open(f)
    )


def holding(f: FeatureView) -> np.ndarray:
    """Both finger pads on the lever."""
    return grasped(f)


def turned(f: FeatureView) -> np.ndarray:
    """The held lever turned down far enough that the latch is free, with a margin."""
    return holding(f) & (f["latch"] >= LATCH_TURNED)


def relocked(f: FeatureView) -> np.ndarray:
    """The lever back above the unlock angle while the latch tip is still inside the frame."""
    return (f["latch"] < LATCH_UNLOCKED) & (f["hinge"] < HINGE_CLEAR)


# --- per-option conditions -----------------------------------------------------


def reach_init(f):
    return ~grasped(f) & gripper_open(f) & ~door_open(f)


def reach_maintain(f):
    """INIT without the gripper: closing it on the way is a mistake to undo, not a lost episode."""
    return ~grasped(f) & ~door_open(f)


def grasp_maintain(f):
    """Closing the gripper breaks ``near`` (gripper no longer open): stay around the grasp point instead."""
    along, across, depth = hand_in_lever_frame(f)
    return (
        (np.abs(along) <= HANDLE_MAINTAIN)
        & (np.abs(across) <= HANDLE_MAINTAIN)
        & (np.abs(depth) <= HANDLE_MAINTAIN)
        & ~door_open(f)
    )


def turn_maintain(f):
    """Letting go of the lever (the handle lost) ends turn: its spring turns it back."""
    return holding(f)


def pull_maintain(f):
    """The handle lost, or the lever back up before the door is clear (relocked), ends pull."""
    return holding(f) & ~relocked(f)


# --- shaping distances (metres) --------------------------------------------------


def reach_distance(f):
    """To the grasp point down a cone from the front, plus how far the gripper is from open and from a front grasp."""
    along, across, depth = hand_in_lever_frame(f)
    lateral = np.hypot(along, across)
    approach, roll = front_cos(f)
    return (
        np.sqrt(lateral**2 + (depth - APPROACH_SLOPE * lateral) ** 2)
        + GRIPPER_SHAPING * np.clip(1.0 - f["gripper"], 0.0, 1.0)
        + TILT_SHAPING * (1.0 - np.clip(approach, 0.0, 1.0))
        + TILT_SHAPING * (1.0 - roll)
    )


def ee_to_handle_distance(f):
    return np.linalg.norm(f["ee_pos"] - f["handle_pos"], axis=-1)


def turn_distance(f):
    """How far the grasp point still has to travel along its arc until the latch counts as turned."""
    return LEVER_RADIUS * np.maximum(LATCH_TURNED - f["latch"], 0.0)


def pull_distance(f):
    """How far the grasp point still has to swing with the door until it counts as open."""
    return HANDLE_HINGE_RADIUS * np.maximum(HINGE_OPEN - f["hinge"], 0.0)


def _spec(name, params, init, term, distance, horizon, maintain, description, progress_weight=PROGRESS_WEIGHT):
    return OptionSpec(name=name, params=params, init=init, term=term, distance=distance, horizon=horizon,
                      maintain=maintain, description=description, shaping_scale=SHAPING_SCALE,
                      progress_weight=progress_weight)


SPECS: dict[str, OptionSpec] = {
    spec.name: spec
    for spec in (
        _spec("reach", ("handle",), reach_init, near, reach_distance, 150, reach_maintain,
              "move the open gripper into a front grasp around the door lever"),
        _spec("grasp", ("handle",), near, holding, ee_to_handle_distance, 100, grasp_maintain,
              "close the gripper on the door lever"),
        _spec("turn", ("handle",), holding, turned, turn_distance, 100, turn_maintain,
              f"turn the held lever down at least {LATCH_TURNED:.2f} rad, until the latch is free",
              ARC_PROGRESS_WEIGHT),
        _spec("pull", ("door",), turned, door_open, pull_distance, 100, pull_maintain,
              f"swing the unlatched door open past {HINGE_OPEN:.1f} rad, holding the lever down",
              ARC_PROGRESS_WEIGHT),
    )
}


def facts(features) -> dict[str, bool]:
    """The ``open_door`` task's facts. ``near_handle`` is the planner's "got to the handle", which grasping keeps
    (the planner: nothing clears near), so a held lever is near too."""
    f = LAYOUT.view(np.asarray(features, dtype=np.float64))
    return {
        "near_handle": bool(near(f) | holding(f)),
        "holding_handle": bool(holding(f)),
        "handle_turned": bool(turned(f)),
        "door_open": bool(door_open(f)),
    }
