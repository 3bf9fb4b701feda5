"""Start states for each kinematic option: origin stagers and probe stagers.

The origin stagers model what an *independent* trainer of each option would
choose, so that after independent training reach -> grasp and carry -> place
are connected but not composable (reach leaves any gripper yaw, grasp was only
trained pre-aligned; carry leaves any cup yaw, place was only trained with the
cup pre-aligned to the slot), while grasp -> lift stays composable. The probe
stagers sample INIT broadly to measure where a policy is competent.
"""

from __future__ import annotations

import math

from retread.domains.kinematic.constants import (
    ABOVE_TARGET,
    GRASP_DZ,
    GRASP_RADIUS,
    GRASP_YAW_TOL,
    LIFTED,
    NEAR_DZ,
    NEAR_RADIUS,
    PI,
    TABLE_HALF,
    TABLE_Z,
    TARGET_HALF,
    TWO_PI,
    WORKSPACE_Z_MAX,
)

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
