"""A fast kinematic tabletop pick-and-place domain (pure Python/numpy, no MuJoCo).

It exists to reproduce, in minutes, the paper's phenomenon: options that are
*connected* (TERM_i implies INIT_j) but not *composable* (option i's result set
is not inside option j's origin set), for tests and demos.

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
* ``context`` in {-1 empty, 0 none, 1 full}: the cup's content, drawn per
  scene. It is in the observation and the features so that policies and sets
  can be conditioned on it, but it has no physical effect.

Observation (float32, 28): see :data:`OBS_NAMES`. Features: :data:`LAYOUT`.

Options and their origin stagers
--------------------------------
The origin stagers model what an *independent* trainer of each option would
choose, so that after independent training reach -> grasp and carry -> place
are connected but not composable (reach leaves any gripper yaw, grasp was only
trained pre-aligned; carry leaves any cup yaw, place was only trained with the
cup pre-aligned to the slot), while grasp -> lift stays composable. The probe
stagers sample INIT broadly to measure where a policy is competent.

Predicates are written once over feature columns: for one feature vector the
columns are Python floats (fast inside the env loop), for an ``(..., F)`` batch
they are numpy arrays (vectorised in the oracle); both return the same values.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from retread.domains.base import Domain, Simulator, Stager
from retread.errors import choose
from retread.skills.features import FeatureLayout, FeatureView
from retread.skills.option import OptionSpec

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

# --- features ------------------------------------------------------------------

LAYOUT = FeatureLayout.of(
    [
        ("ee_pos", 3),
        ("ee_quat", 4),
        ("gripper", 1),
        ("cup_pos", 3),
        ("cup_quat", 4),
        ("target_pos", 3),
        ("context", 1),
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
CONTEXT = LAYOUT.slice("context").start

OBS_NAMES = (
    "ee_x", "ee_y", "ee_z", "sin_psi", "cos_psi", "gripper",
    "cup_x", "cup_y", "cup_z", "sin_2psi_c", "cos_2psi_c",
    "sin_2(psi-psi_c)", "cos_2(psi-psi_c)",
    "ee-cup_x", "ee-cup_y", "ee-cup_z",
    "target_x", "target_y",
    "cup-target_x", "cup-target_y", "cup-target_z",
    "sin_2(psi_c-psi_t)", "cos_2(psi_c-psi_t)", "sin_2psi_t", "cos_2psi_t",
    "held", "tipped", "context",
)  # fmt: skip
OBS = {name: i for i, name in enumerate(OBS_NAMES)}


# Relative vectors are observed in decimetres: centimetre precision then moves the
# network's inputs by 0.1, not 0.01, which SAC picks up several times faster.
REL_SCALE = 10.0


def _obs_bounds():
    low = np.empty(len(OBS_NAMES), dtype=np.float32)
    high = np.empty(len(OBS_NAMES), dtype=np.float32)
    for i, name in enumerate(OBS_NAMES):
        if name.startswith(("sin", "cos")) or name == "context":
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
    "tx", "ty", "psit", "context", "collided",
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
        self.context = float(min(int(3.0 * u[6]), 2) - 1)  # -1 empty, 0 none, 1 full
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
                1.0 if self.held else 0.0, 1.0 if self.tipped else 0.0, self.context,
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
                self.context,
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


# --- predicates over feature columns ----------------------------------------


def _yaw_quat(angle: np.ndarray) -> np.ndarray:
    """wxyz quaternions of rotations by ``angle`` about z."""
    half = 0.5 * np.asarray(angle, dtype=np.float64)
    return np.column_stack([np.cos(half), np.zeros_like(half), np.zeros_like(half), np.sin(half)])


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


# --- stagers ----------------------------------------------------------------------


def _disk(rng, radius):
    r = radius * math.sqrt(rng.random())
    th = TWO_PI * rng.random()
    return r * math.cos(th), r * math.sin(th)


def _u(rng, lo, hi):
    return lo + (hi - lo) * rng.random()


def _flip(rng):
    """The cup's handle axis is symmetric: an aligned yaw is aligned modulo pi."""
    return PI if rng.random() < 0.5 else 0.0


def _upright_cup(sim):
    sim.set_cup_on_table(sim.cx, sim.cy, sim.psic)


def _stage_held(sim, rng, cx, cy, cz, psic, *, radius, dz, yaw):
    olx, oly = _disk(rng, radius)
    sim.set_held(cx, cy, cz, psic, olx, oly, _u(rng, *dz), _u(rng, -yaw, yaw) + _flip(rng))


# Origin stagers: where an independent trainer would start each option.


def reach_origin(sim, rng):
    """Open gripper anywhere above the table, any yaw."""
    _upright_cup(sim)
    sim.set_gripper(_u(rng, -0.3, 0.3), _u(rng, -0.3, 0.3), _u(rng, 0.12, 0.35), _u(rng, -PI, PI), 1.0)


def grasp_origin(sim, rng):
    """Open gripper already at the grasp point, pre-aligned with the handle (|dyaw| <= 0.08)."""
    _upright_cup(sim)
    dx, dy = _disk(rng, 0.01)
    psi = sim.psic + _u(rng, -0.08, 0.08) + _flip(rng)
    sim.set_gripper(sim.cx + dx, sim.cy + dy, sim.cz + _u(rng, 0.035, 0.055), psi, 1.0)


_AS_GRASPED = dict(radius=0.012, dz=(0.03, 0.06), yaw=0.12)  # how grasp leaves the cup in the hand
_ANY_GRASP = dict(radius=GRASP_RADIUS, dz=GRASP_DZ, yaw=GRASP_YAW_TOL)  # any grasp the physics allows


def lift_origin(sim, rng):
    """Cup held on the table as grasp leaves it (aligned, ee 0.03-0.06 above the cup bottom)."""
    _stage_held(sim, rng, sim.cx, sim.cy, TABLE_Z, sim.psic, **_AS_GRASPED)


def carry_origin(sim, rng):
    """Cup held at carry height (0.18-0.25) anywhere over the table, any cup yaw.

    Lift stops as soon as the cup passes LIFTED (0.10): its ends sit just above carry's
    maintenance bound, where carry never had to mind its height."""
    h = TARGET_HALF
    _stage_held(sim, rng, _u(rng, -h, h), _u(rng, -h, h), _u(rng, 0.18, 0.25), _u(rng, -PI, PI), **_AS_GRASPED)


def place_origin(sim, rng):
    """Cup held right above the target (<= 0.015, z 0.10-0.14), already aligned with the slot (<= 0.08)."""
    dx, dy = _disk(rng, 0.015)
    psic = sim.psit + _u(rng, -0.08, 0.08) + _flip(rng)
    _stage_held(sim, rng, sim.tx + dx, sim.ty + dy, _u(rng, 0.10, 0.14), psic, **_AS_GRASPED)


# Probe stagers: broad samplers over INIT.


def reach_probe(sim, rng):
    _upright_cup(sim)
    if rng.random() < 0.3:  # around the cup, low
        dx, dy = _disk(rng, 0.1)
        x, y, z = sim.cx + dx, sim.cy + dy, _u(rng, 0.02, 0.15)
    else:
        x, y, z = _u(rng, -0.45, 0.45), _u(rng, -0.45, 0.45), _u(rng, 0.02, 0.45)
    sim.set_gripper(x, y, z, _u(rng, -PI, PI), 1.0)


def grasp_probe(sim, rng):
    _upright_cup(sim)
    dx, dy = _disk(rng, NEAR_RADIUS * 0.999)
    dz = _u(rng, NEAR_DZ[0] + 1e-4, NEAR_DZ[1] - 1e-4)
    sim.set_gripper(sim.cx + dx, sim.cy + dy, sim.cz + dz, _u(rng, -PI, PI), 1.0)


def lift_probe(sim, rng):
    cz = TABLE_Z if rng.random() < 0.5 else _u(rng, 0.0, LIFTED)
    _stage_held(sim, rng, sim.cx, sim.cy, cz, sim.psic, **_ANY_GRASP)


def carry_probe(sim, rng):
    h = TABLE_HALF - 0.02
    _stage_held(sim, rng, _u(rng, -h, h), _u(rng, -h, h), _u(rng, LIFTED, 0.35), _u(rng, -PI, PI), **_ANY_GRASP)


def place_probe(sim, rng):
    """All of INIT: any height the gripper can hold the cup at above the target, not just low ones."""
    dx, dy = _disk(rng, ABOVE_TARGET * 0.999)
    z = _u(rng, LIFTED, WORKSPACE_Z_MAX - GRASP_DZ[1])
    _stage_held(sim, rng, sim.tx + dx, sim.ty + dy, z, _u(rng, -PI, PI), **_ANY_GRASP)


ORIGIN_STAGERS = {"reach": reach_origin, "grasp": grasp_origin, "lift": lift_origin, "carry": carry_origin, "place": place_origin}
PROBE_STAGERS = {"reach": reach_probe, "grasp": grasp_probe, "lift": lift_probe, "carry": carry_probe, "place": place_probe}


# --- the domain ---------------------------------------------------------------------


class KinematicDomain(Domain):
    """Reach, grasp, lift, carry, place a cup on a kinematic tabletop."""

    name = "kinematic"
    layout = LAYOUT
    option_names = ("reach", "grasp", "lift", "carry", "place")

    def make_simulator(self, seed: int | None = None) -> KinematicSimulator:
        return KinematicSimulator(seed)

    def option_specs(self) -> dict[str, OptionSpec]:
        return SPECS

    def origin_stagers(self) -> dict[str, Stager]:
        return ORIGIN_STAGERS

    def probe_stagers(self) -> dict[str, Stager]:
        return PROBE_STAGERS

    def oracle_embedding(self, features: FeatureView) -> np.ndarray:
        """States relative to the objects: where the cup and target are on the table does not matter."""
        a = np.atleast_2d(features.array)
        rel_cup = a[:, EE_X:EE_X + 3] - a[:, CUP_X:CUP_X + 3]
        cup_to_target = a[:, CUP_X:CUP_X + 2] - a[:, TARGET_X:TARGET_X + 2]
        return np.column_stack([
            rel_cup, a[:, EE_CUP_YAW], a[:, GRIPPER], a[:, GRASPED], a[:, CUP_Z],
            cup_to_target, a[:, CUP_TARGET_YAW], a[:, TIPPED], a[:, CONTEXT],
        ])  # fmt: skip

    def start_pose(self, option: str, features: FeatureView) -> tuple[np.ndarray, np.ndarray]:
        """The pose a start of ``option`` is judged by, in the frame that matters to it.

        reach/grasp/lift: gripper relative to the cup, with the gripper-handle yaw;
        carry: the cup's position (its height is what carry cares about);
        place: the cup relative to the target, with the cup-slot yaw.
        """
        a = np.atleast_2d(features.array)
        choose("option", option, self.option_names)
        if option == "carry":
            return a[:, CUP_X:CUP_X + 3], _yaw_quat(np.zeros(len(a)))
        if option == "place":
            return a[:, CUP_X:CUP_X + 3] - a[:, TARGET_X:TARGET_X + 3], _yaw_quat(a[:, CUP_TARGET_YAW])
        return a[:, EE_X:EE_X + 3] - a[:, CUP_X:CUP_X + 3], _yaw_quat(a[:, EE_CUP_YAW])

    def facts(self, features: np.ndarray) -> dict[str, bool]:
        view = LAYOUT.view(features)
        if view.array.ndim == 1:
            return {name: bool(fn(view)) for name, fn in FACTS.items()}
        return {name: np.asarray(fn(view), dtype=bool) for name, fn in FACTS.items()}
