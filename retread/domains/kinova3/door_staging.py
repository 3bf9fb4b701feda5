"""Start states for each door option: the origin stagers and the broader probe stagers.

Built from the cup scene's blocks (:mod:`.staging`): IK teleports, no driving.
For a held lever, the door's joints are set first, then the hand is put where a
real front grasp holds the lever -- the grip site's pose relative to the lever
and the finger angles, measured by closing the gripper on the lever: once per
simulator for the origins (:func:`held_lever`), at every draw from a broadly
drawn open hand for the probes (:func:`grip_lever`) -- and one control step
with the gripper closing lets the contacts settle. The lever's frame
(:func:`~.door_options.lever_axes`) turns with the latch and the hinge, so a
grasp measured on the level lever serves every angle.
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
from retread.domains.kinova3.door_options import LAYOUT, SPECS, front_grasp_orientation, lever_axes
from retread.domains.kinova3.door_simulator import Kinova3DoorSimulator
from retread.domains.kinova3.staging import (
    CALIBRATION_STEPS,
    HOLD_SETTLE_STEPS,
    calibrated_grasp,
    close_on_object,
    redraw,
    rot_axis,
    sample_squeeze,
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
    mat = front_grasp_orientation(v, n)
    if roll:
        mat = rot_axis(-n, roll) @ mat
    if tilt[0]:
        mat = rot_axis(np.cos(tilt[1]) * u + np.sin(tilt[1]) * v, tilt[0]) @ mat
    return point + frame @ np.asarray(offset, dtype=np.float64), mat


def set_door(sim: Kinova3DoorSimulator, hinge: float, latch: float) -> None:
    sim.set_door_joints(hinge, latch)
    sim.finish_staging()


def lever_in_hand(sim: Kinova3DoorSimulator) -> dict:
    """The finger angles, the closing command and the grip site's pose in the lever's frame: what
    :func:`stage_holding_lever` puts back."""
    point, frame = lever_frame(sim)
    ee_pos, ee_mat = sim.ee_pose()
    return {
        "gripper_qpos": sim.d.qpos[sim.grip_qpos].copy(),
        "command": float(np.mean(sim.gripper_model.current_action)),  # how far the closing command has ramped
        "offset": frame.T @ (ee_pos - point),
        "rotation": frame.T @ ee_mat,
        "grasped": bool(sim.features()[LAYOUT_GRASPED]),
    }


def held_lever(sim: Kinova3DoorSimulator) -> dict:
    """:func:`lever_in_hand` of a real front grasp of the lever, door shut (:func:`~.staging.calibrated_grasp`)."""

    def measure():
        set_door(sim, 0.0, 0.0)
        ok = stage_open_hand(sim, *front_grasp(sim))
        sim.settle(CALIBRATION_STEPS, gripper=1.0)
        return {**lever_in_hand(sim), "ik_ok": ok}

    return calibrated_grasp(sim, "lever", measure)


#: where :func:`grip_lever` draws the open hand: (along, across, out) ranges in the lever's frame, the approach
#: axis's tilt and the roll about it; real grasp and turn ends hold the lever 1-2 cm deeper than the calibrated
#: grasp, up to 2.5 cm along and 1.3 cm across it, rolled 20-40 deg and tilted up to 30 deg to it
GRIP_OFFSET = ((-0.025, 0.025), (-0.02, 0.02), (-0.025, 0.01))
GRIP_TILT_DEG = 35.0
GRIP_ROLL = np.radians(45.0)


def grip_lever(sim: Kinova3DoorSimulator, rng: np.random.Generator) -> dict | None:
    """:func:`lever_in_hand` of a real front grasp of the shut door's level lever from an open hand anywhere in
    :data:`GRIP_OFFSET`, tilted and rolled up to :data:`GRIP_TILT_DEG` and :data:`GRIP_ROLL`, the fingers just
    touching or squeezed (:func:`~.staging.close_on_object`, :func:`~.staging.sample_squeeze`), and the
    hinge angle closing it left (the hand presses the door into its frame); None if that does not hold."""
    set_door(sim, 0.0, 0.0)
    offset = [rng.uniform(*bounds) for bounds in GRIP_OFFSET]
    hand = front_grasp(sim, offset, sample_tilt(rng, GRIP_TILT_DEG), rng.uniform(-GRIP_ROLL, GRIP_ROLL))
    if not (stage_open_hand(sim, *hand) and close_on_object(sim, sample_squeeze(rng))):
        return None
    return {**lever_in_hand(sim), "hinge": float(LAYOUT.view(sim.features())["hinge"])}


def stage_holding_lever(sim: Kinova3DoorSimulator, hinge: float, latch: float, along: float = 0.0,
                        pitch: float = 0.0, *, grasp: dict | None = None, settle: int = HOLD_SETTLE_STEPS) -> bool:
    """The lever held in a front grasp at these door angles, as ``grasp`` holds it (:func:`lever_in_hand`; default
    the calibrated :func:`held_lever`), ``along`` the lever from there and turned by ``pitch`` about the closing
    axis (the fingers stay on the lever's top and bottom faces)."""
    grasp = held_lever(sim) if grasp is None else grasp
    set_door(sim, hinge, latch)
    point, frame = lever_frame(sim)
    ee_mat = frame @ grasp["rotation"]
    if pitch:
        ee_mat = rot_axis(ee_mat[:, 0], pitch) @ ee_mat
    _, ok = sim.solve_ik(point + frame @ (grasp["offset"] + np.array([along, 0.0, 0.0])), ee_mat)
    sim.set_gripper(grasp["gripper_qpos"], grasp["command"])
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
    """Open gripper anywhere on the way to the lever: one drawn share of the way scales the hand's offset from the
    grasp point (from 5 mm outside TERM to 30 cm out of the door, +-15 cm along and across the lever), the approach
    axis's tilt off the door's normal (up to 60 deg) and the roll about it (up to +-90 deg) together.

    Scaling them together puts as many probes in the last few centimetres, nearly lined up, as far out and badly
    turned: the hand from home (reach's origin, ~50 cm away) passes through both, and a policy trained on these
    starts sees TERM from its first episodes (``broad_start_fraction``)."""

    def draw():
        share = rng.uniform()
        offset = (share * rng.uniform(-0.15, 0.15), share * rng.uniform(-0.15, 0.15),
                  NEAR_DEPTH + 0.005 + share * (0.30 - NEAR_DEPTH - 0.005))
        tilt = sample_tilt(rng, share * 60.0)
        return stage_open_hand(sim, *front_grasp(sim, offset, tilt, share * rng.uniform(-np.pi / 2, np.pi / 2)))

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
    """The lever held as a real grasp of it leaves it (:func:`grip_lever`), anywhere from level to just short of
    turned, the door as that grasp left it.

    The calibrated grasp alone held every start at one pose and one finger angle (+-2 cm along, pitched): grasp's
    real ends (fingers at first touch, the hand 1.4 cm deeper and rolled 20-30 deg to the lever) lay outside all
    of turn's recorded starts.
    """

    def draw():
        grasp = grip_lever(sim, rng)
        return grasp is not None and stage_holding_lever(sim, grasp["hinge"], rng.uniform(0.0, LATCH_TURNED - 0.05),
                                                         grasp=grasp)

    redraw(sim, SPECS["turn"], draw)


def pull_origin(sim: Kinova3DoorSimulator, rng: np.random.Generator) -> None:
    """The lever held turned LATCH_TURNED to +0.1 rad, +-1 cm along it, pitched +-0.1 rad; door shut."""
    redraw(sim, SPECS["pull"], lambda: stage_holding_lever(
        sim, 0.0, rng.uniform(LATCH_TURNED, LATCH_TURNED + 0.1), rng.uniform(-0.01, 0.01), rng.uniform(-0.1, 0.1)))


def pull_probe(sim: Kinova3DoorSimulator, rng: np.random.Generator) -> None:
    """The lever held as a real grasp of it leaves it (:func:`grip_lever`), turned LATCH_TURNED to 1.55 rad; the door
    shut or ajar up to HINGE_CLEAR.

    Turn's real ends hold the lever with the hand rolled 25-30 deg and tilted up to 27 deg to it and the fingers
    wider apart, which the calibrated grasp alone never staged.
    """

    def draw():
        grasp = grip_lever(sim, rng)
        return grasp is not None and stage_holding_lever(sim, rng.uniform(0.0, HINGE_CLEAR),
                                                         rng.uniform(LATCH_TURNED, 1.55), grasp=grasp)

    redraw(sim, SPECS["pull"], draw)


ORIGIN_STAGERS = {"reach": reach_origin, "grasp": grasp_origin, "turn": turn_origin, "pull": pull_origin}
PROBE_STAGERS = {"reach": reach_probe, "grasp": grasp_probe, "turn": turn_probe, "pull": pull_probe}
