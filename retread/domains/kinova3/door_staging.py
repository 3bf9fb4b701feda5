"""Start states for each door option: the origin stagers and the broader probe stagers.

Built from the cup scene's blocks (:mod:`.staging`): IK teleports, no driving.
For a held lever, the door's joints are set first, then the hand is put where a
real front grasp holds the lever -- the grip site's pose relative to the lever
and the finger angles, measured once per simulator by closing the gripper on
the lever (:func:`held_lever`) -- and one control step with the gripper closing
lets the contacts settle. The lever's frame (:func:`~.door_options.lever_axes`)
turns with the latch and the hinge, so one calibration serves every angle.
"""

from __future__ import annotations

import numpy as np

from retread.domains.kinova3.constants import (
    FRONT_DEG,
    HINGE_CLEAR,
    LATCH_TURNED,
    NEAR_ACROSS,
    NEAR_ALONG,
    NEAR_DEPTH,
)
from retread.domains.kinova3.door_options import LAYOUT, SPECS, lever_axes
from retread.domains.kinova3.door_simulator import Kinova3DoorSimulator
from retread.domains.kinova3.staging import (
    CALIBRATION_STEPS,
    HOLD_SETTLE_STEPS,
    calibrated_grasp,
    redraw,
    rot_axis,
    sample_tilt,
    stage_open_hand,
)

LAYOUT_GRASPED = LAYOUT.slice("grasped").start


def lever_frame(sim: Kinova3DoorSimulator) -> tuple[np.ndarray, np.ndarray]:
    """(grasp point, rotation whose columns are the lever's u, v, n) at the door's current joint angles."""
    f = LAYOUT.view(sim.features())
    return f["handle_pos"].copy(), np.column_stack(lever_axes(f))


def front_grasp(sim: Kinova3DoorSimulator, offset=(0.0, 0.0, 0.0), tilt: tuple[float, float] = (0.0, 0.0),
                roll: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Grip-site pose of a front grasp: approach axis into the door, closing axis along the lever's height.

    ``offset`` is (along, across, out) in the lever's frame; ``tilt`` (angle, direction) turns the approach
    axis away from the normal, ``roll`` turns the hand about it.
    """
    point, frame = lever_frame(sim)
    u, v, n = frame.T
    mat = np.column_stack([v, np.cross(-n, v), -n])  # site x = v, site z = -n
    if roll:
        mat = rot_axis(-n, roll) @ mat
    if tilt[0]:
        mat = rot_axis(np.cos(tilt[1]) * u + np.sin(tilt[1]) * v, tilt[0]) @ mat
    return point + frame @ np.asarray(offset, dtype=np.float64), mat


def set_door(sim: Kinova3DoorSimulator, hinge: float, latch: float) -> None:
    sim.set_door_joints(hinge, latch)
    sim.finish_staging()


def held_lever(sim: Kinova3DoorSimulator) -> dict:
    """Finger angles and grip-site pose (lever frame) of a real front grasp of the lever, door shut
    (:func:`~.staging.calibrated_grasp`)."""

    def measure():
        set_door(sim, 0.0, 0.0)
        ok = stage_open_hand(sim, *front_grasp(sim))
        sim.settle(CALIBRATION_STEPS, gripper=1.0)
        point, frame = lever_frame(sim)
        ee_pos, ee_mat = sim.ee_pose()
        return {
            "gripper_qpos": sim.d.qpos[sim.grip_qpos].copy(),
            "offset": frame.T @ (ee_pos - point),
            "rotation": frame.T @ ee_mat,
            "grasped": bool(sim.features()[LAYOUT_GRASPED]),
            "ik_ok": ok,
        }

    return calibrated_grasp(sim, "lever", measure)


def stage_holding_lever(sim: Kinova3DoorSimulator, hinge: float, latch: float, along: float = 0.0,
                        pitch: float = 0.0, *, settle: int = HOLD_SETTLE_STEPS) -> bool:
    """The lever held in a front grasp at these door angles, ``along`` the lever from the calibrated grasp and
    turned by ``pitch`` about the closing axis (the fingers stay on the lever's top and bottom faces)."""
    grasp = held_lever(sim)
    set_door(sim, hinge, latch)
    point, frame = lever_frame(sim)
    ee_mat = frame @ grasp["rotation"]
    if pitch:
        ee_mat = rot_axis(ee_mat[:, 0], pitch) @ ee_mat
    _, ok = sim.solve_ik(point + frame @ (grasp["offset"] + np.array([along, 0.0, 0.0])), ee_mat)
    sim.set_gripper(grasp["gripper_qpos"], 1.0)
    sim.finish_staging()
    if settle:
        sim.settle(settle, gripper=1.0)
    return ok and bool(sim.features()[LAYOUT_GRASPED] > 0.5) and not sim.violations()


# --- reach -------------------------------------------------------------------------


def reach_origin(sim: Kinova3DoorSimulator, rng: np.random.Generator) -> None:
    """Robosuite's own reset pose (home joints + N(0, 0.02) noise, drawn in new_scene), gripper opened, door shut."""
    sim.open_gripper()
    sim.finish_staging()


def reach_probe(sim: Kinova3DoorSimulator, rng: np.random.Generator) -> None:
    """Open gripper anywhere between the arm and the lever: 4-30 cm out of the door, +-15 cm along and across
    the lever, approach axis up to 60 deg off the door's normal, rolled +-90 deg."""

    def draw():
        offset = (rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15), rng.uniform(0.04, 0.30))
        return stage_open_hand(sim, *front_grasp(sim, offset, sample_tilt(rng, 60.0), rng.uniform(-np.pi / 2, np.pi / 2)))

    redraw(sim, SPECS["reach"], draw)


# --- grasp -------------------------------------------------------------------------


def grasp_origin(sim: Kinova3DoorSimulator, rng: np.random.Generator) -> None:
    """Open front grasp at the grasp point, door shut: within 5 mm, 0-5 mm out, 3 deg, rolled +-0.1 rad."""

    def draw():
        offset = (rng.uniform(-0.005, 0.005), rng.uniform(-0.005, 0.005), rng.uniform(0.0, 0.005))
        return stage_open_hand(sim, *front_grasp(sim, offset, sample_tilt(rng, 3.0), rng.uniform(-0.1, 0.1)))

    redraw(sim, SPECS["grasp"], draw)


def grasp_probe(sim: Kinova3DoorSimulator, rng: np.random.Generator) -> None:
    """Anywhere in ``near``: 90 % of each position tolerance, the approach and the roll up to 90 % of FRONT_DEG off."""
    limit = np.radians(0.9 * FRONT_DEG)

    def draw():
        offset = 0.9 * np.array([NEAR_ALONG, NEAR_ACROSS, NEAR_DEPTH]) * rng.uniform(-1.0, 1.0, 3)
        tilt = (limit * np.sqrt(rng.uniform()), rng.uniform(-np.pi, np.pi))
        return stage_open_hand(sim, *front_grasp(sim, offset, tilt, rng.uniform(-limit, limit)))

    redraw(sim, SPECS["grasp"], draw)


# --- lever in hand -----------------------------------------------------------------


def turn_origin(sim: Kinova3DoorSimulator, rng: np.random.Generator) -> None:
    """The level lever held where the calibrated grasp holds it, +-1 cm along it, pitched +-0.1 rad; door shut."""
    redraw(sim, SPECS["turn"], lambda: stage_holding_lever(sim, 0.0, 0.0, rng.uniform(-0.01, 0.01), rng.uniform(-0.1, 0.1)))


def turn_probe(sim: Kinova3DoorSimulator, rng: np.random.Generator) -> None:
    """The lever held anywhere from level to just short of turned, +-2 cm along it, pitched +-0.25 rad; door shut."""
    redraw(sim, SPECS["turn"], lambda: stage_holding_lever(
        sim, 0.0, rng.uniform(0.0, LATCH_TURNED - 0.05), rng.uniform(-0.02, 0.02), rng.uniform(-0.25, 0.25)))


def pull_origin(sim: Kinova3DoorSimulator, rng: np.random.Generator) -> None:
    """The lever held turned LATCH_TURNED to +0.1 rad, +-1 cm along it, pitched +-0.1 rad; door shut."""
    redraw(sim, SPECS["pull"], lambda: stage_holding_lever(
        sim, 0.0, rng.uniform(LATCH_TURNED, LATCH_TURNED + 0.1), rng.uniform(-0.01, 0.01), rng.uniform(-0.1, 0.1)))


def pull_probe(sim: Kinova3DoorSimulator, rng: np.random.Generator) -> None:
    """The lever held turned LATCH_TURNED to 1.55 rad, +-2 cm along it, pitched +-0.25 rad; door shut or ajar up to
    HINGE_CLEAR."""
    redraw(sim, SPECS["pull"], lambda: stage_holding_lever(
        sim, rng.uniform(0.0, HINGE_CLEAR), rng.uniform(LATCH_TURNED, 1.55), rng.uniform(-0.02, 0.02),
        rng.uniform(-0.25, 0.25)))


ORIGIN_STAGERS = {"reach": reach_origin, "grasp": grasp_origin, "turn": turn_origin, "pull": pull_origin}
PROBE_STAGERS = {"reach": reach_probe, "grasp": grasp_probe, "turn": turn_probe, "pull": pull_probe}
