"""Start states for each option of the cup scene, and the staging blocks every Kinova3 scene shares.

An *origin stager* is the start distribution an independent trainer of that
option would pick (paper: each option trained on its own); a *probe stager*
samples the same INIT more broadly, to map where a policy is competent.

Staging teleports, it does not drive: arm joints come from damped-least-squares
IK on ``qpos`` (MuJoCo Jacobians, no physics steps). For cup-in-hand starts the
fingers are set to a calibrated closed-on-cup configuration, the cup's free
joint is put between them, and one control step with the gripper closing lets
the contacts settle. The controller goals are then re-synced to the pose so the
arm does not jump. A sampled pose whose open fingers would cut into the cup, or
that collides, is redrawn inside the stager.

The rotations, :func:`stage_open_hand`, :func:`close_on_object`, :func:`calibrated_grasp` and :func:`redraw`
serve every scene (:mod:`.door_staging` builds on them).
"""

from __future__ import annotations

from typing import Callable

import mujoco
import numpy as np

from retread.domains.kinova3.constants import (
    CARRY_XY,
    CUP_HALF_HEIGHT,
    EE_DOWN_MAT,
    LIFT_HEIGHT,
    NEAR_XY,
    NEAR_Z,
    PLACEMENT_X,
    PLACEMENT_Y,
    TABLE_OFFSET,
)
from retread.domains.kinova3.options import LAYOUT, SPECS
from retread.domains.kinova3.simulator import Kinova3Base, Kinova3Simulator
from retread.skills.option import OptionSpec

HOLD_SETTLE_STEPS = 1
CALIBRATION_STEPS = 14
MAX_CLOSING_STEPS = 20  # from fully open the pads meet a 4-6 cm object after 6-9 control steps
MAX_REDRAWS = 30
LAYOUT_GRASPED = LAYOUT.slice("grasped").start
_FLIP = np.diag([1.0, -1.0, -1.0])  # cup frame from grip-site frame: cup axis = -approach axis
# grip-site x is the pads' axis: the Robotiq pads sit at +-3.4 cm along it and close along it
IN_HAND_SHIFT = ((-0.015, 0.015), (-0.015, 0.01))  # m, :func:`sample_in_hand`'s range along grip y and z
IN_HAND_SWING_DEG = 55.0  # about the pads' axis
IN_HAND_LEAN_DEG = 15.0  # about grip y: towards a pad
IN_HAND_SHARE = 0.6  # of a cup-in-hand probe's draws off the calibrated grasp (the rest keep it, as origins do)
#: control steps (drawn in this range) a probe handed the cup by an upstream option holds it, the gripper closing,
#: before it starts: a real grasp has held it that long and more by the time lift or carry hands over, and its grip has
#: settled (the opening falls from 0.38 to 0.37 and the cup sinks ~1 mm in the fingers over ~30 steps; a full cup
#: swings in them or falls out). From 65 of carry's real hand-overs of a full cup re-staged and started at once, place
#: set it down in 48 % of the runs; held 30 steps first, in 15 % of the 39 the hold did not tip; as carry left them,
#: in 14 % (development seeds)
SETTLED_GRIP_STEPS = (20, 60)
#: of carry's probes, the share drawn where lift hands over (:func:`carry_probe`)
CARRY_HANDOVER_SHARE = 0.5


# --- rotations -------------------------------------------------------------------


def rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_axis(axis, angle: float) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=np.float64), float(angle))
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


def mat2quat(mat) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.asarray(mat, dtype=np.float64).reshape(9))
    return quat


def gripper_down(yaw: float = 0.0, tilt: float = 0.0, tilt_dir: float = 0.0) -> np.ndarray:
    """Grip-site orientation: top-down, turned by ``yaw`` about world z, tilted by ``tilt`` about a horizontal axis."""
    mat = rot_z(yaw) @ EE_DOWN_MAT
    if tilt:
        mat = rot_axis((np.cos(tilt_dir), np.sin(tilt_dir), 0.0), tilt) @ mat
    return mat


def sample_tilt(rng, max_deg: float) -> tuple[float, float]:
    return float(np.radians(max_deg) * np.sqrt(rng.uniform())), float(rng.uniform(-np.pi, np.pi))


def sample_disk(rng, radius: float) -> np.ndarray:
    r = radius * np.sqrt(rng.uniform())
    a = rng.uniform(-np.pi, np.pi)
    return np.array([r * np.cos(a), r * np.sin(a)])


def table_top_z(sim: Kinova3Base) -> float:
    return float(sim.d.site_xpos[sim.table_site][2])


def _cup_xy(sim: Kinova3Simulator) -> np.ndarray:
    return sim.d.xpos[sim.cup_body][:2].copy()


def _target_xy(sim: Kinova3Simulator) -> np.ndarray:
    return sim.d.xpos[sim.target_body][:2].copy()


# --- building blocks -------------------------------------------------------------


def stage_open_hand(sim: Kinova3Base, ee_pos, ee_mat) -> bool:
    """Arm at (ee_pos, ee_mat) by IK, gripper fully open, the scene's objects left where they are."""
    _, ok = sim.solve_ik(ee_pos, ee_mat)
    sim.open_gripper()
    sim.finish_staging()
    return ok and sim.object_penetration() < 1e-4 and not sim.violations()


def close_on_object(sim: Kinova3Base, squeeze: int) -> bool:
    """Close the gripper where the hand is until both pads touch the object, then ``squeeze`` more control steps.

    ``squeeze`` 0 leaves the fingers as a grasp option's TERM does (the first step both pads touch: the fingers
    wider apart, the object where closing pushed it), :data:`CALIBRATION_STEPS` about as tight as the calibrated
    grasp. False if the pads never both touch or the grasp is lost.
    """
    grasped = sim.layout.slice("grasped").start
    for _ in range(MAX_CLOSING_STEPS):
        sim.settle(1, gripper=1.0)
        if sim.features()[grasped] > 0.5:
            sim.settle(squeeze, gripper=1.0)
            return bool(sim.features()[grasped] > 0.5) and not sim.violations()
    return False


def sample_squeeze(rng) -> int:
    """Steps :func:`close_on_object` keeps closing: none half the time (as a grasp's TERM leaves the object), else up
    to :data:`CALIBRATION_STEPS`."""
    return 0 if rng.uniform() < 0.5 else int(rng.integers(1, CALIBRATION_STEPS + 1))


def calibrated_grasp(sim: Kinova3Base, what: str, measure: Callable[[], dict]) -> dict:
    """A real grasp of the scene's object, measured once per simulator by ``measure`` (which stages it and
    returns its numbers, ``grasped`` among them).

    Measured in a fixed scene (seed 0), so every simulator calibrates the same way whatever it was doing;
    the caller's scene is restored afterwards.
    """
    if sim._held_grasp is not None:
        return sim._held_grasp
    saved, saved_rng = sim.get_state(), sim.env.rng
    sim.new_scene(np.random.default_rng(0))
    grasp = measure()
    sim.set_state(saved)
    sim.env.rng = saved_rng
    if not grasp["grasped"]:
        raise RuntimeError(f"calibrating the Kinova3 grasp failed: the closed gripper did not hold the {what}")
    sim._held_grasp = grasp
    return grasp


def held_grasp(sim: Kinova3Simulator) -> dict:
    """Finger angles and cup offset (grip-site frame) of a real top-down grasp of the cup, cup contents "none",
    at the table centre (:func:`calibrated_grasp`)."""

    def measure():
        sim.env.set_contents(0)
        table_z = table_top_z(sim)
        cup_pos = np.array([*(TABLE_OFFSET[:2]), table_z + CUP_HALF_HEIGHT + 1e-4])
        sim.set_cup_pose(cup_pos, (1.0, 0.0, 0.0, 0.0))
        ok = stage_open_hand(sim, cup_pos, EE_DOWN_MAT)
        sim.settle(CALIBRATION_STEPS, gripper=1.0)
        ee_pos, ee_mat = sim.ee_pose()
        cup_now = sim.d.xpos[sim.cup_body].copy()
        return {
            "gripper_qpos": sim.d.qpos[sim.grip_qpos].copy(),
            "cup_offset": ee_mat.T @ (cup_now - ee_pos),
            "grasped": bool(sim.features()[LAYOUT_GRASPED]),
            "ik_ok": ok,
        }

    return calibrated_grasp(sim, "cup", measure)


def stage_holding(sim: Kinova3Simulator, cup_pos, ee_mat, *, settle: int = HOLD_SETTLE_STEPS,
                  in_hand: tuple[np.ndarray, np.ndarray] | None = None, q_seed=None) -> bool:
    """Cup held in the closed gripper, cup centre at ``cup_pos``, gripper orientation ``ee_mat``; the calibrated
    grasp, or ``in_hand`` = (shift of the cup, rotation vector of its turn), both in the grip-site frame, off it
    (:func:`sample_in_hand`). The arm's IK starts from ``q_seed`` (default: home, whose posture it keeps)."""
    grasp = held_grasp(sim)
    shift, turn = in_hand if in_hand is not None else (np.zeros(3), np.zeros(3))
    cup_pos = np.asarray(cup_pos, dtype=np.float64)
    ee_pos = cup_pos - ee_mat @ (grasp["cup_offset"] + shift)
    _, ok = sim.solve_ik(ee_pos, ee_mat, q_seed)
    sim.set_gripper(grasp["gripper_qpos"], 1.0)
    angle = float(np.linalg.norm(turn))
    in_hand_turn = rot_axis(turn / angle, angle) if angle > 0 else np.eye(3)
    sim.set_cup_pose(cup_pos, mat2quat(ee_mat @ in_hand_turn @ _FLIP))
    sim.finish_staging()
    if settle:
        sim.settle(settle, gripper=1.0)
    return ok


def sample_in_hand(rng) -> tuple[np.ndarray, np.ndarray]:
    """A grasp off the calibrated one, as a chain really hands the cup over (95 % of the starts the chain-finetuned
    lift and carry were handed: up to ~1 cm off along the pads' width and the approach axis, swung up to ~30 deg
    about the pads' axis, ~45 deg where carry really ends, leaning ~12 deg towards a pad): the cup shifted within
    :data:`IN_HAND_SHIFT` (grip y, z; the pads clamp along x), swung within :data:`IN_HAND_SWING_DEG` and leaning
    within :data:`IN_HAND_LEAN_DEG`, as a rotation vector in the grip-site frame."""
    shift = np.array([0.0, *(rng.uniform(low, high) for low, high in IN_HAND_SHIFT)])
    swing, lean = (np.radians(rng.uniform(-limit, limit)) for limit in (IN_HAND_SWING_DEG, IN_HAND_LEAN_DEG))
    return shift, np.array([swing, lean, 0.0])


def probe_in_hand(rng) -> tuple[np.ndarray, np.ndarray] | None:
    """A cup-in-hand probe's grasp: :func:`sample_in_hand` :data:`IN_HAND_SHARE` of the time, else the calibrated
    one (None)."""
    return sample_in_hand(rng) if rng.uniform() < IN_HAND_SHARE else None


def settled_grip_steps(rng) -> int:
    """How long a probe handed the cup holds it before it starts: a draw from :data:`SETTLED_GRIP_STEPS`."""
    return int(rng.integers(SETTLED_GRIP_STEPS[0], SETTLED_GRIP_STEPS[1] + 1))


def redraw(sim: Kinova3Base, spec: OptionSpec, draw: Callable[[], bool]) -> None:
    """Call ``draw`` until it stages a clean state inside ``spec``'s INIT.

    After :data:`MAX_REDRAWS` it gives up and leaves the last draw: OptionEnv
    checks INIT itself and starts a fresh scene.
    """
    for _ in range(MAX_REDRAWS):
        if draw() and bool(spec.init(sim.layout.view(sim.features()))) and not sim.violations():
            return


# --- reach -------------------------------------------------------------------------


def reach_origin(sim: Kinova3Simulator, rng: np.random.Generator) -> None:
    """Robosuite's own reset pose (home joints + N(0, 0.02) noise, drawn in new_scene), gripper opened."""
    sim.open_gripper()
    sim.finish_staging()


def reach_probe(sim: Kinova3Simulator, rng: np.random.Generator) -> None:
    """Open gripper anywhere over the table: 8-35 cm up, yaw +-90 deg, tilted up to 30 deg."""
    table_z = table_top_z(sim)
    cup_xy = _cup_xy(sim)

    def draw():
        xy = np.array([rng.uniform(-0.25, 0.2), rng.uniform(-0.3, 0.3)]) + np.asarray(TABLE_OFFSET[:2])
        z = table_z + rng.uniform(0.08, 0.35)
        if np.linalg.norm(xy - cup_xy) < 0.09 and z < table_z + 2 * CUP_HALF_HEIGHT + 0.06:
            return False  # would start inside or on top of the cup
        return stage_open_hand(sim, [*xy, z], gripper_down(rng.uniform(-np.pi / 2, np.pi / 2), *sample_tilt(rng, 30.0)))

    redraw(sim, SPECS["reach"], draw)


# --- grasp -------------------------------------------------------------------------


def _grasp_pose(sim, rng, xy_radius, dz_range, max_tilt_deg, yaw_range):
    cup = sim.d.xpos[sim.cup_body].copy()
    pos = cup + np.array([*sample_disk(rng, xy_radius), rng.uniform(*dz_range)])
    return pos, gripper_down(rng.uniform(-yaw_range, yaw_range), *sample_tilt(rng, max_tilt_deg))


def grasp_origin(sim: Kinova3Simulator, rng: np.random.Generator) -> None:
    """Open gripper straight over the cup at grasp height: xy within 6 mm, 0-1 cm high, yaw +-0.15 rad."""
    redraw(sim, SPECS["grasp"], lambda: stage_open_hand(sim, *_grasp_pose(sim, rng, 0.006, (0.0, 0.01), 3.0, 0.15)))


def grasp_probe(sim: Kinova3Simulator, rng: np.random.Generator) -> None:
    """Anywhere in ``near``: xy within 1.8 cm, +-1.3 cm in height, yaw +-90 deg, tilted up to 20 deg."""
    xy, dz = 0.9 * NEAR_XY, 0.9 * NEAR_Z
    redraw(sim, SPECS["grasp"], lambda: stage_open_hand(sim, *_grasp_pose(sim, rng, xy, (-dz, dz), 20.0, np.pi / 2)))


# --- cup in hand ---------------------------------------------------------------------


def _hold_at(sim, cup_xy, height, yaw, tilt=(0.0, 0.0), in_hand=None, settle=HOLD_SETTLE_STEPS) -> bool:
    table_z = table_top_z(sim)
    cup_pos = np.array([cup_xy[0], cup_xy[1], table_z + CUP_HALF_HEIGHT + height])
    stage_holding(sim, cup_pos, gripper_down(yaw, *tilt), in_hand=in_hand, settle=settle)
    f = sim.features()
    return bool(f[LAYOUT_GRASPED] > 0.5) and not sim.violations()


def lift_origin(sim: Kinova3Simulator, rng: np.random.Generator) -> None:
    """Cup where the scene put it, standing on the table, grasped top-down (yaw +-0.15 rad)."""
    cup_xy = _cup_xy(sim)
    redraw(sim, SPECS["lift"], lambda: _hold_at(sim, cup_xy, 5e-4, rng.uniform(-0.15, 0.15)))


def lift_probe(sim: Kinova3Simulator, rng: np.random.Generator) -> None:
    """Cup grasped anywhere over the placement area, 0-8 cm up, yaw +-90 deg, tilted up to 10 deg, off the
    calibrated grasp (:func:`sample_in_hand`) :data:`IN_HAND_SHARE` of the time; or, as often as the cup stands on
    the table, grasped for real where it stands: the fingers closed from an open hand anywhere grasp's probe starts
    (:func:`close_on_object`), which is where a grasp really ends."""

    def draw():
        on_table = rng.uniform() < 0.3
        if on_table and rng.uniform() < IN_HAND_SHARE:
            xy, dz = 0.9 * NEAR_XY, 0.9 * NEAR_Z
            return (stage_open_hand(sim, *_grasp_pose(sim, rng, xy, (-dz, dz), 20.0, np.pi / 2))
                    and close_on_object(sim, sample_squeeze(rng)))
        xy = np.array([rng.uniform(*PLACEMENT_X), rng.uniform(*PLACEMENT_Y)]) + np.asarray(TABLE_OFFSET[:2])
        height = 5e-4 if on_table else rng.uniform(0.0, 0.08)
        tilt = sample_tilt(rng, 10.0) if height > 0.01 else (0.0, 0.0)
        in_hand = probe_in_hand(rng) if height > 0.02 else None
        return _hold_at(sim, xy, height, rng.uniform(-np.pi / 2, np.pi / 2), tilt, in_hand)

    redraw(sim, SPECS["lift"], draw)


def carry_origin(sim: Kinova3Simulator, rng: np.random.Generator) -> None:
    """Cup held straight above where the scene put it, bottom 12 +- 1 cm above the table."""
    cup_xy = _cup_xy(sim)
    yaw = lambda: rng.uniform(-0.15, 0.15)  # noqa: E731
    redraw(sim, SPECS["carry"], lambda: _hold_at(sim, cup_xy + sample_disk(rng, 0.01), rng.uniform(0.11, 0.13), yaw()))


def carry_probe(sim: Kinova3Simulator, rng: np.random.Generator) -> None:
    """Cup held anywhere over the table, bottom 11-30 cm up, yaw +-90 deg, tilted up to 10 deg, off the calibrated
    grasp (:func:`sample_in_hand`) :data:`IN_HAND_SHARE` of the time; or, :data:`CARRY_HANDOVER_SHARE` of the time,
    where lift hands over: over where the scene put the cup (within 2 cm), bottom 10-14 cm up, yaw +-0.3 rad, the hand
    tilted up to 20 deg, and held :data:`SETTLED_GRIP_STEPS` first.

    A hand raised by a policy is not level (lift's own recorded ends tilt it ~10 deg, up to ~15), and carry ends more
    tilted from a tilted start (19 against 17 deg), which place is steep in. Broad probes alone left the end model
    taking its ends from carry's upright origin there: place after lift -> carry was predicted 42 % on the end model's
    starts, 34 % with these probes, 29 % measured (``benchmarks/end_model.py``, development seeds)."""
    cup_xy = _cup_xy(sim)

    def draw():
        if rng.uniform() < CARRY_HANDOVER_SHARE:
            return _hold_at(
                sim, cup_xy + sample_disk(rng, 0.02), rng.uniform(LIFT_HEIGHT, LIFT_HEIGHT + 0.04), rng.uniform(-0.3, 0.3),
                sample_tilt(rng, 20.0), probe_in_hand(rng), settled_grip_steps(rng),
            )
        xy = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.3, 0.3)]) + np.asarray(TABLE_OFFSET[:2])
        in_hand = probe_in_hand(rng)
        return _hold_at(
            sim, xy, rng.uniform(LIFT_HEIGHT + 0.01, 0.30), rng.uniform(-np.pi / 2, np.pi / 2), sample_tilt(rng, 10.0),
            in_hand,
        )

    redraw(sim, SPECS["carry"], draw)


def place_origin(sim: Kinova3Simulator, rng: np.random.Generator) -> None:
    """Cup held over the target (within 1.5 cm), bottom 12 +- 1 cm above the table."""
    target_xy = _target_xy(sim)
    yaw = lambda: rng.uniform(-0.15, 0.15)  # noqa: E731
    redraw(sim, SPECS["place"], lambda: _hold_at(sim, target_xy + sample_disk(rng, 0.015), rng.uniform(0.11, 0.13), yaw()))


def place_probe(sim: Kinova3Simulator, rng: np.random.Generator) -> None:
    """Cup held within 2.5 cm over the target, bottom 11-36 cm up, yaw +-90 deg, tilted up to 30 deg, off the
    calibrated grasp (:func:`sample_in_hand`) :data:`IN_HAND_SHARE` of the time, and held there
    :data:`SETTLED_GRIP_STEPS` before place starts.

    All of INIT the arm can hold the cup in, not just where place trains: carry really ends
    21-33 cm up and 6-28 deg tilted, and probes only up to 25 cm and 10 deg left the
    competence model extrapolating there (76 % predicted, 39 % measured).
    """
    target_xy = _target_xy(sim)

    def draw():
        return _hold_at(
            sim,
            target_xy + sample_disk(rng, CARRY_XY - 0.005),
            rng.uniform(LIFT_HEIGHT + 0.01, 0.36),
            rng.uniform(-np.pi / 2, np.pi / 2),
            sample_tilt(rng, 30.0),
            probe_in_hand(rng),
            settled_grip_steps(rng),
        )

    redraw(sim, SPECS["place"], draw)


ORIGIN_STAGERS = {
    "reach": reach_origin,
    "grasp": grasp_origin,
    "lift": lift_origin,
    "carry": carry_origin,
    "place": place_origin,
}
PROBE_STAGERS = {
    "reach": reach_probe,
    "grasp": grasp_probe,
    "lift": lift_probe,
    "carry": carry_probe,
    "place": place_probe,
}
