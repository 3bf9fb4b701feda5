"""Kinova3 (robosuite/MuJoCo): one arm, two scenes, two domains.

``kinova3`` is pick-and-place (paper section V.A): a cup, a target, five
options. ``kinova3-door`` is door opening: robosuite's latched door on the
same table in front of the same arm, options reach, grasp, turn and pull.
Both scenes share the arm, its controller, the state format and the
observation layout (:class:`~.simulator.Kinova3Base`), so a policy trained in
one runs in the other unchanged: the door's lever takes the cup's place.

Importing this package is cheap: the option predicates are pure numpy and
robosuite/MuJoCo are loaded only when a simulator is built
(:meth:`Kinova3Domain.make_simulator`). The Gymnasium ids
``retread/Kinova3PickPlace-{Reach,Grasp,Lift,Carry,Place}-v0`` and
``retread/Kinova3Door-{Reach,Grasp,Turn,Pull}-v0`` are registered by
:mod:`retread.domains`.
"""

from __future__ import annotations

import importlib

import numpy as np

from retread.domains.base import Domain, Stager
from retread.domains.kinova3 import door_options
from retread.domains.kinova3.constants import CUP_HALF_HEIGHT, EE_DOWN_QUAT, OSC_MAX_ROTATION, OSC_MAX_TRANSLATION
from retread.domains.kinova3.options import (CONTENTS_FEATURE, LAYOUT, OPTION_NAMES, SPECS, cup_axis_cos, in_hand,
                                             in_hand_pose)
from retread.domains.kinova3.options import facts as _facts
from retread.errors import choose
from retread.skills.option import OptionSpec

__all__ = ["Kinova3Domain", "Kinova3DoorDomain"]


def hand_embedding(features, obj: str) -> list[np.ndarray]:
    """The oracle's columns every Kinova3 scene shares: the grip site relative to the object it grasps
    (cup or lever), the hand's orientation, grip opening and grasp state."""
    ee, pos = np.atleast_2d(features["ee_pos"]), np.atleast_2d(features[obj])
    return [ee - pos, np.atleast_2d(features["ee_quat"]), np.atleast_1d(features["gripper"]),
            np.atleast_1d(features["grasped"])]


#: where robosuite's reset puts the grip site, pointing down: the mean of reach's origin set (home joints +
#: N(0, 0.02) noise; 1-1.4 cm spread), so a hand sent there restarts reach where it was trained to start
HOME_EE_POS = np.array([-0.127, -0.025, 0.960])
HOME_REACHED = (0.01, 0.05)  # m, rad: home, within reach's own spread
HOMING_STEP = (0.4, 1.0)  # of the OSC's most per step: 2 cm, and as fast as it turns
CLEARANCE = 0.03  # m over the cup's top before the hand moves across: low, it would sweep the cup over


def rotation_to(q: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The world-frame rotation vector (as OSC takes it) from orientation ``q`` to ``goal``, both (w, x, y, z):
    goal * conj(q), in numpy (importing scipy's rotations here would cost every ``import retread``)."""
    w1, v1, w2, v2 = goal[0], goal[1:], q[0], -q[1:]
    w, v = w1 * w2 - v1 @ v2, w1 * v2 + w2 * v1 + np.cross(v1, v2)
    if w < 0:  # the shorter way round
        w, v = -w, -v
    norm = np.linalg.norm(v)
    return v * (2.0 * np.arctan2(norm, w) / norm) if norm > 1e-12 else np.zeros(3)


def homing_action(view) -> np.ndarray | None:
    """One OSC step of the open hand towards home (None once there): straight up first while it is below the cup's
    top, then to the home position and orientation."""
    ee, quat = view["ee_pos"][0], view["ee_quat"][0]
    move = HOME_EE_POS - ee
    if ee[2] < view["cup_pos"][0, 2] + CUP_HALF_HEIGHT + CLEARANCE:
        move[:2] = 0.0
    turn = rotation_to(quat, EE_DOWN_QUAT)
    if np.linalg.norm(HOME_EE_POS - ee) < HOME_REACHED[0] and np.linalg.norm(turn) < HOME_REACHED[1]:
        return None
    return np.concatenate([np.clip(move / OSC_MAX_TRANSLATION, -HOMING_STEP[0], HOMING_STEP[0]),
                           np.clip(turn / OSC_MAX_ROTATION, -HOMING_STEP[1], HOMING_STEP[1]), [-1.0]])


class _Kinova3Scene(Domain):
    """What a Kinova3 domain names rather than defines: its simulator class and its staging module
    (robosuite is imported only when either is first used)."""

    _simulator: str  # "module:Class"
    _staging: str  # module with ORIGIN_STAGERS and PROBE_STAGERS

    def make_simulator(self, seed: int | None = None):
        module, cls = self._simulator.split(":")
        return getattr(importlib.import_module(module), cls)(seed=seed)

    def origin_stagers(self) -> dict[str, Stager]:
        return importlib.import_module(self._staging).ORIGIN_STAGERS

    def probe_stagers(self) -> dict[str, Stager]:
        return importlib.import_module(self._staging).PROBE_STAGERS


class Kinova3Domain(_Kinova3Scene):
    """Kinova Gen3 arm, green cup, green target; reach -> grasp -> lift -> carry -> place."""

    name = "kinova3"
    summary = "robosuite/MuJoCo, the robot"
    layout = LAYOUT
    option_names = OPTION_NAMES
    _simulator = "retread.domains.kinova3.simulator:Kinova3Simulator"
    _staging = "retread.domains.kinova3.staging"

    def option_specs(self) -> dict[str, OptionSpec]:
        return SPECS

    def settle_action(self, features: np.ndarray) -> np.ndarray | None:
        """With nothing in hand: open the gripper and take the hand home (:func:`homing_action`), where reach was
        trained to start. A failed reach or grasp often leaves a finger leaning the cup or the gripper half closed:
        released, a leaning cup stands up or falls, and the plan is made from what it did. From where a failure
        leaves the hand (over the cup, or a metre off after a place) the zoo's reach succeeds about half the time."""
        view = self.layout.view(np.asarray(features)[None])
        return None if in_hand(view)[0] else homing_action(view)

    def facts(self, features: np.ndarray) -> dict[str, bool]:
        return _facts(features)

    def oracle_embedding(self, features) -> np.ndarray:
        """Gripper relative to the cup, cup relative to target and table, hand orientation, grip state, cup tilt and
        contents, and where the cup sits in the hand when the hand holds it (:func:`~.options.in_hand_pose`).

        Tilt is cos(cup axis, up), not a quaternion component: the cup's w also changes with
        yaw, which place does not care about, so it would blur tilted starts with yawed ones. The in-hand pose is
        what the chain's failures differ in: lift after a real grasp fails from grasps ~1 cm off along the pads,
        carry tips cups swung ~25 deg about the pads' axis, and every staged start used to hold the calibrated grasp.
        """
        cup, target = (np.atleast_2d(features[k]) for k in ("cup_pos", "target_pos"))
        table_z = np.atleast_1d(features["table_z"])
        offset, axis = in_hand_pose(features)
        held = (np.atleast_1d(features["grasped"]) > 0.5)[:, None]  # an open hand holds nothing: zeros, which add no distance
        return np.column_stack([
            *hand_embedding(features, "cup_pos"), cup[:, 2] - table_z, (cup - target)[:, :2],
            np.atleast_1d(cup_axis_cos(features)), np.atleast_1d(features[CONTENTS_FEATURE]),
            held * np.atleast_2d(offset), held * np.atleast_2d(axis),
        ])  # fmt: skip

    def start_pose(self, option: str, features) -> tuple[np.ndarray, np.ndarray]:
        """reach: the absolute hand pose (as the paper); grasp/lift: the hand relative to the cup;
        carry: the cup's position above the table; place: the cup relative to the target."""
        choose("option", option, self.option_names)
        ee, cup, quat = (np.atleast_2d(features[k]) for k in ("ee_pos", "cup_pos", "ee_quat"))
        if option == "reach":
            return ee, quat
        if option == "carry":
            return cup - np.column_stack([np.zeros((len(cup), 2)), np.atleast_1d(features["table_z"])]), quat
        if option == "place":
            return cup - np.atleast_2d(features["target_pos"]), quat
        return ee - cup, quat


#: per OSC action dimension, how far a residual corrects the cup's reach at the lever: 1 cm per step of position
#: (the cup's reach brings the hand there; it stops ~1.4 cm along the lever, at TERM's edge), the whole rotation
#: (it never learnt to turn the hand), none of the gripper (it opens the hand already)
RESIDUAL_SCALE = (0.2, 0.2, 0.2, 1.0, 1.0, 1.0, 0.0)
#: the most of the turn to the lever the cup's reach is shown (CupView): tilts it was trained from
CUP_VIEW_MAX_TURN_DEG = 20.0


class Kinova3DoorDomain(_Kinova3Scene):
    """Kinova Gen3 arm before robosuite's latched door; reach -> grasp -> turn -> pull.

    reach and grasp are the pick-and-place options with the lever in the cup's place: same names and
    schemas (the planner's ``open_door`` calls them on the handle), same observation, so the cup's policies
    load here; their INIT and TERM are the door's (a front grasp of the lever, not a top-down one of a cup).
    """

    name = "kinova3-door"
    summary = "robosuite/MuJoCo, the robot at a door"
    layout = door_options.LAYOUT
    option_names = door_options.OPTION_NAMES
    _simulator = "retread.domains.kinova3.door_simulator:Kinova3DoorSimulator"
    _staging = "retread.domains.kinova3.door_staging"

    def option_specs(self) -> dict[str, OptionSpec]:
        return door_options.SPECS

    def facts(self, features: np.ndarray) -> dict[str, bool]:
        return door_options.facts(features)

    def oracle_embedding(self, features) -> np.ndarray:
        """The cup scene's hand columns (gripper relative to the lever, orientation, grip state), then the door:
        lever and hinge angles, and where the door stands (its normal's yaw)."""
        return np.column_stack([
            *hand_embedding(features, "handle_pos"), np.atleast_1d(features["latch"]),
            np.atleast_1d(features["hinge"]), np.atleast_1d(features["door_yaw"]),
        ])  # fmt: skip

    def residual_view(self, source: Domain, option: str) -> dict:
        """The cup scene's reach sees the lever through :class:`~.cup_view.CupView`."""
        if not (source.name == "kinova3" and option == "reach"):
            return super().residual_view(source, option)
        from retread.domains.kinova3.cup_view import typical_cup_observation

        return {"view": "cup", "source": source.name, "max_turn_deg": CUP_VIEW_MAX_TURN_DEG,
                "cup_observation": typical_cup_observation(source).tolist(), "scale": list(RESIDUAL_SCALE)}

    def make_view(self, settings: dict):
        from retread.domains.kinova3.cup_view import CupView

        return CupView(settings["cup_observation"], settings["max_turn_deg"]), np.asarray(settings["scale"])

    def start_pose(self, option: str, features) -> tuple[np.ndarray, np.ndarray]:
        """reach: the absolute hand pose (as the paper); grasp, turn, pull: the hand relative to the lever."""
        choose("option", option, self.option_names)
        ee, handle, quat = (np.atleast_2d(features[k]) for k in ("ee_pos", "handle_pos", "ee_quat"))
        return (ee, quat) if option == "reach" else (ee - handle, quat)
