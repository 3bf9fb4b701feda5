"""The kinematic simulator: a gripper, a cup and a target slot on a table, as Python floats.

World (metres, radians; table top at z = 0, table x, y in [-0.4, 0.4])
-------------------------------------------------------------------------
* A free-floating two-finger gripper: position ``p``, yaw ``psi``, opening
  ``g`` in [0, 1] (1 = open). Action (5-D, in [-1, 1]): ``dp = 0.02 a[0:3]``,
  ``dpsi = 0.2 a[3]``, ``a[4] > 0`` opens (target 1) else closes (target 0);
  ``g`` moves toward its target by 0.34 per step (3 steps to close). ``p`` is
  clipped to x, y in [-0.6, 0.6], z in [0, 0.5].
* A cup (cylinder r = 0.03, h = 0.09) with bottom position ``c`` and yaw
  ``psi_c``. It has a handle, so the grasp axis is defined modulo pi.
* A target slot on the table at ``t`` (z = 0) with yaw ``psi_t``; a placed cup
  must match it modulo pi.
* Grasping: when ``g`` drops below 0.3 with the fingers around the cup
  (horizontal distance from ``p`` to the cup axis < 0.025 and
  ``p_z - c_z`` in [0.02, 0.07]) the cup becomes held if the yaw is aligned
  (``|wrap_pi(psi - psi_c)| < 0.25``); otherwise the fingers hit the handle and
  knock the cup over (``cup_tipped``). A held cup moves rigidly with the
  gripper (position, yaw, and its offset rotates with the gripper); it cannot
  be pushed through the table. Opening (``g > 0.5``) releases it: dropped from
  more than 0.03 it tips over, else it lands upright (``c_z = 0``).
* Constraints (:meth:`KinematicSimulator.violations`): ``collision`` - the
  gripper went below z = 0.01 (table), or a closed gripper (``g < 0.5``, not
  holding) moved (> 5 mm in a step) within 0.045 of the cup axis below the
  cup's rim, which also knocks the cup over; ``cup_tipped``; ``cup_off_table``
  - the cup's x or y is beyond the table edge (|x| or |y| > 0.4). Collision is
  sticky for the rest of the scene.
* ``contents`` in {-1 empty, 0 none, 1 full}: what the cup holds, drawn per
  scene. It is in the observation and the features so that policies and sets
  can be conditioned on it, but it has no physical effect.

Observation (float32, 28): see :data:`OBS_NAMES`. Features: :data:`LAYOUT`.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from retread.domains.base import Simulator
from retread.domains.kinematic.constants import (
    CLOSED,
    CUP_HEIGHT,
    CUP_SCENE_HALF,
    DEFAULT_GRIPPER,
    GRASP_CLOSE,
    GRASP_DZ,
    GRASP_RADIUS,
    GRASP_YAW_TOL,
    GRIP_RATE,
    MIN_CUP_TARGET,
    MOVE_STEP,
    PI,
    PUSH_MIN_MOVE,
    PUSH_RADIUS,
    RELEASE_OPEN,
    SAFE_DROP,
    TABLE_CONTACT_Z,
    TABLE_HALF,
    TABLE_Z,
    TARGET_HALF,
    TWO_PI,
    WORKSPACE_XY,
    WORKSPACE_Z_MAX,
    YAW_STEP,
)
from retread.domains.kinematic.options import LAYOUT

OBS_NAMES = (
    "ee_x", "ee_y", "ee_z", "sin_psi", "cos_psi", "gripper",
    "cup_x", "cup_y", "cup_z", "sin_2psi_c", "cos_2psi_c",
    "sin_2(psi-psi_c)", "cos_2(psi-psi_c)",
    "ee-cup_x", "ee-cup_y", "ee-cup_z",
    "target_x", "target_y",
    "cup-target_x", "cup-target_y", "cup-target_z",
    "sin_2(psi_c-psi_t)", "cos_2(psi_c-psi_t)", "sin_2psi_t", "cos_2psi_t",
    "held", "tipped", "contents",
)  # fmt: skip
OBS = {name: i for i, name in enumerate(OBS_NAMES)}


# Relative vectors are observed in decimetres: centimetre precision then moves the
# network's inputs by 0.1, not 0.01, which SAC picks up several times faster.
REL_SCALE = 10.0


def _obs_bounds():
    low = np.empty(len(OBS_NAMES), dtype=np.float32)
    high = np.empty(len(OBS_NAMES), dtype=np.float32)
    for i, name in enumerate(OBS_NAMES):
        if name.startswith(("sin", "cos")) or name == "contents":
            low[i], high[i] = -1.0, 1.0
        elif name in ("gripper", "held", "tipped"):
            low[i], high[i] = 0.0, 1.0
        elif "-" in name:  # relative vectors, in REL_SCALE units
            low[i], high[i] = -2.0 * REL_SCALE, 2.0 * REL_SCALE
        else:  # absolute positions
            low[i], high[i] = -1.0, 1.0
    return low, high


STATE_MAGIC = float(0x4B494E45)  # "KINE"
STATE_VERSION = 1.0
STATE_FIELDS = (
    "px", "py", "pz", "psi", "g",
    "cx", "cy", "cz", "psic", "tipped", "held",
    "olx", "oly", "oz", "dpsi",
    "tx", "ty", "psit", "contents", "collided",
)  # fmt: skip
_HEADER = 3  # magic, version, payload length


def wrap_pi(x: float) -> float:
    """Angle to [-pi, pi)."""
    return x - TWO_PI * math.floor((x + PI) / TWO_PI)


def wrap_half_pi(x: float) -> float:
    """Angle modulo pi, to [-pi/2, pi/2) (the cup's handle axis is symmetric)."""
    return x - PI * math.floor(x / PI + 0.5)

# --- the simulator ----------------------------------------------------------


class KinematicSimulator(Simulator):
    """The scene as Python floats; one :meth:`step` is a few microseconds."""

    layout = LAYOUT
    action_space = gym.spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)
    observation_space = gym.spaces.Box(*_obs_bounds(), dtype=np.float32)

    def __init__(self, seed: int | None = None):
        self.new_scene(np.random.default_rng(seed))

    # -- scene and staging helpers (used by the stagers) --

    def new_scene(self, rng: np.random.Generator) -> None:
        u = rng.random(8).tolist()  # one draw: resets are frequent
        cx, cy = CUP_SCENE_HALF * (2.0 * u[0] - 1.0), CUP_SCENE_HALF * (2.0 * u[1] - 1.0)
        tx, ty = TARGET_HALF * (2.0 * u[2] - 1.0), TARGET_HALF * (2.0 * u[3] - 1.0)
        while math.hypot(tx - cx, ty - cy) < MIN_CUP_TARGET:  # target at least 0.15 from the cup
            tx, ty = (TARGET_HALF * (2.0 * v - 1.0) for v in rng.random(2).tolist())
        psic, psit = PI * (2.0 * u[4] - 1.0), PI * (2.0 * u[5] - 1.0)
        self.tx, self.ty, self.psit = tx, ty, psit
        self.contents = float(min(int(3.0 * u[6]), 2) - 1)  # -1 empty, 0 none, 1 full
        self.set_cup_on_table(cx, cy, psic)
        self.set_gripper(*DEFAULT_GRIPPER, 0.0, 1.0)

    def set_gripper(self, x: float, y: float, z: float, psi: float, g: float) -> None:
        """Free (not holding) gripper pose; clears the collision flag."""
        self.px, self.py, self.pz = float(x), float(y), float(z)
        self.psi, self.g = wrap_pi(float(psi)), float(g)
        self.held = False
        self.olx = self.oly = self.oz = self.dpsi = 0.0
        self.collided = False

    def set_cup_on_table(self, x: float, y: float, psic: float) -> None:
        self.cx, self.cy, self.cz = float(x), float(y), TABLE_Z
        self.psic = wrap_pi(float(psic))
        self.tipped = False
        self.held = False

    def set_held(self, cx, cy, cz, psic, olx, oly, oz, dpsi, g: float = 0.0) -> None:
        """Cup at (c, psic) held by a closed gripper with offset (ol in the gripper frame, oz) and yaw offset dpsi."""
        psi = wrap_pi(float(psic) + float(dpsi))
        cs, sn = math.cos(psi), math.sin(psi)
        self.set_gripper(cx + cs * olx - sn * oly, cy + sn * olx + cs * oly, cz + oz, psi, g)
        self.cx, self.cy, self.cz, self.psic = float(cx), float(cy), float(cz), wrap_pi(float(psic))
        self.tipped = False
        self.held = True
        self.olx, self.oly, self.oz = float(olx), float(oly), float(oz)
        self.dpsi = wrap_pi(self.psi - self.psic)

    # -- Simulator API --

    def step(self, action) -> None:
        a0, a1, a2, a3, a4 = action.tolist() if hasattr(action, "tolist") else action
        if not (a0 == a0 and a1 == a1 and a2 == a2 and a3 == a3 and a4 == a4):
            raise ValueError(f"action contains NaN: {action!r}")
        a0 = -1.0 if a0 < -1.0 else (1.0 if a0 > 1.0 else a0)
        a1 = -1.0 if a1 < -1.0 else (1.0 if a1 > 1.0 else a1)
        a2 = -1.0 if a2 < -1.0 else (1.0 if a2 > 1.0 else a2)
        a3 = -1.0 if a3 < -1.0 else (1.0 if a3 > 1.0 else a3)

        g_prev = self.g
        if a4 > 0.0:
            g = g_prev + GRIP_RATE
            if g > 1.0:
                g = 1.0
        else:
            g = g_prev - GRIP_RATE
            if g < 0.0:
                g = 0.0
        ox, oy, oz_prev = self.px, self.py, self.pz
        px = ox + MOVE_STEP * a0
        py = oy + MOVE_STEP * a1
        pz = oz_prev + MOVE_STEP * a2
        px = -WORKSPACE_XY if px < -WORKSPACE_XY else (WORKSPACE_XY if px > WORKSPACE_XY else px)
        py = -WORKSPACE_XY if py < -WORKSPACE_XY else (WORKSPACE_XY if py > WORKSPACE_XY else py)
        pz = 0.0 if pz < 0.0 else (WORKSPACE_Z_MAX if pz > WORKSPACE_Z_MAX else pz)
        psi = self.psi + YAW_STEP * a3
        if psi >= PI or psi < -PI:
            psi = wrap_pi(psi)
        held = self.held
        if held and pz < self.oz:  # a held cup rests on the table; the gripper cannot push it through
            pz = self.oz
        self.px, self.py, self.pz, self.psi, self.g = px, py, pz, psi, g

        if held:
            cs, sn = math.cos(psi), math.sin(psi)
            olx, oly = self.olx, self.oly
            self.cx = px - (cs * olx - sn * oly)
            self.cy = py - (sn * olx + cs * oly)
            cz = pz - self.oz
            self.psic = wrap_pi(psi - self.dpsi)
            if g > RELEASE_OPEN:
                self.held = False
                self.olx = self.oly = self.oz = self.dpsi = 0.0
                if cz > SAFE_DROP:
                    self.tipped = True  # dropped from a height: falls over
                cz = TABLE_Z
            self.cz = cz
        elif not self.tipped:
            dx, dy = px - self.cx, py - self.cy
            hd2 = dx * dx + dy * dy
            dz = pz - self.cz
            if g < GRASP_CLOSE <= g_prev and hd2 < GRASP_RADIUS * GRASP_RADIUS and GRASP_DZ[0] <= dz <= GRASP_DZ[1]:
                dyaw = psi - self.psic
                if abs(dyaw - PI * math.floor(dyaw / PI + 0.5)) < GRASP_YAW_TOL:
                    cs, sn = math.cos(psi), math.sin(psi)
                    self.held = True
                    self.olx = cs * dx + sn * dy
                    self.oly = -sn * dx + cs * dy
                    self.oz = dz
                    self.dpsi = wrap_pi(dyaw)
                else:
                    self.tipped = True  # fingers hit the handle
            elif g < CLOSED and hd2 < PUSH_RADIUS * PUSH_RADIUS and dz < CUP_HEIGHT:
                mx, my, mz = px - ox, py - oy, pz - oz_prev
                if mx * mx + my * my + mz * mz > PUSH_MIN_MOVE * PUSH_MIN_MOVE:
                    self.tipped = True  # a closed gripper shoves the cup over
                    self.collided = True
        if pz < TABLE_CONTACT_Z:
            self.collided = True

    def observation(self) -> np.ndarray:
        psi, psic, psit = self.psi, self.psic, self.psit
        px, py, pz, cx, cy, cz, tx, ty = self.px, self.py, self.pz, self.cx, self.cy, self.cz, self.tx, self.ty
        d = 2.0 * (psi - psic)
        e = 2.0 * (psic - psit)
        return np.array(
            [
                px, py, pz, math.sin(psi), math.cos(psi), self.g,
                cx, cy, cz, math.sin(2.0 * psic), math.cos(2.0 * psic),
                math.sin(d), math.cos(d),
                REL_SCALE * (px - cx), REL_SCALE * (py - cy), REL_SCALE * (pz - cz),
                tx, ty,
                REL_SCALE * (cx - tx), REL_SCALE * (cy - ty), REL_SCALE * cz,
                math.sin(e), math.cos(e), math.sin(2.0 * psit), math.cos(2.0 * psit),
                1.0 if self.held else 0.0, 1.0 if self.tipped else 0.0, self.contents,
            ],
            dtype=np.float32,
        )  # fmt: skip

    def features(self) -> np.ndarray:
        psi, psic = self.psi, self.psic
        hw, hz = math.cos(0.5 * psic), math.sin(0.5 * psic)
        if self.tipped:  # yaw, then 90 degrees about x: visibly lying on its side
            r = math.sqrt(0.5)
            cup_q = (hw * r, hw * r, hz * r, hz * r)
        else:
            cup_q = (hw, 0.0, 0.0, hz)
        d = psi - psic
        e = psic - self.psit
        return np.array(
            [
                self.px, self.py, self.pz,
                math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi),
                self.g,
                self.cx, self.cy, self.cz,
                *cup_q,
                self.tx, self.ty, TABLE_Z,
                self.contents,
                1.0 if self.held else 0.0,
                TABLE_Z,
                abs(e - PI * math.floor(e / PI + 0.5)),
                abs(d - PI * math.floor(d / PI + 0.5)),
                1.0 if self.tipped else 0.0,
            ],
            dtype=np.float64,
        )  # fmt: skip

    def get_state(self) -> np.ndarray:
        return np.array(
            [STATE_MAGIC, STATE_VERSION, float(len(STATE_FIELDS))] + [float(getattr(self, f)) for f in STATE_FIELDS],
            dtype=np.float64,
        )

    def set_state(self, state: np.ndarray) -> None:
        s = np.asarray(state, dtype=np.float64).ravel()
        want = _HEADER + len(STATE_FIELDS)
        if s.size < _HEADER or s[0] != STATE_MAGIC:
            raise ValueError(
                f"not a kinematic-domain state: expected a vector starting with magic {STATE_MAGIC:.0f} "
                f"(version {STATE_VERSION:.0f}, {want} values), got {s.size} values starting "
                f"{s[:3].tolist()} - is it a state from another domain or model?"
            )
        if s[1] != STATE_VERSION or s[2] != len(STATE_FIELDS) or s.size != want:
            raise ValueError(
                f"kinematic-domain state of version {s[1]:g} with {s[2]:g} fields ({s.size} values); "
                f"this simulator reads version {STATE_VERSION:g} with {len(STATE_FIELDS)} fields ({want} values)"
            )
        for name, value in zip(STATE_FIELDS, s[_HEADER:].tolist()):
            setattr(self, name, value)
        self.held, self.tipped, self.collided = bool(self.held), bool(self.tipped), bool(self.collided)

    def violations(self) -> tuple[str, ...]:
        out = ()
        if self.collided:
            out += ("collision",)
        if self.tipped:
            out += ("cup_tipped",)
        if abs(self.cx) > TABLE_HALF or abs(self.cy) > TABLE_HALF:
            out += ("cup_off_table",)
        return out
