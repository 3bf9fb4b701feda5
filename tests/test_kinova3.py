"""Kinova3 pick-and-place domain: scene, simulator state, predicates, stagers, Gymnasium envs.

One simulator per module (building one takes ~1 s); every test stages what it needs.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

from retread.planning import htn
import pytest

from retread.domains.base import Continue, StartDistribution
from retread.domains import env_id
from retread.domains.kinova3 import Kinova3Domain

GYM_IDS = {option: env_id("kinova3", option) for option in Kinova3Domain.option_names}
from retread.domains.kinova3 import options as opts
from retread.domains.kinova3.constants import (
    CUP_HALF_HEIGHT,
    CUP_MASS,
    CUP_RADIUS,
    EE_DOWN_QUAT,
    LIFT_HEIGHT,
    MIN_SEPARATION,
    TABLE_OFFSET,
)
from retread.domains.kinova3.options import LAYOUT
from retread.errors import RetreadError
from retread.skills.observation import leading_space, width
from retread.skills.option import TERM_BONUS

pytestmark = pytest.mark.robosuite

OPTIONS = ("reach", "grasp", "lift", "carry", "place")
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def domain():
    return Kinova3Domain()


@pytest.fixture(scope="module")
def sim(domain):
    sim = domain.make_simulator(seed=0)
    yield sim
    sim.close()


def view(features):
    return LAYOUT.view(np.asarray(features, dtype=np.float64))


def stage(domain, sim, option, rng, kind="origin"):
    sim.new_scene(rng)
    (domain.origin_stager if kind == "origin" else domain.probe_stager)(option)(sim, rng)
    return sim.features()


def scripted_action(option, features):
    """A hand-written controller per option: shows each option is achievable from its origin."""
    f = view(features)
    ee, cup, target, table_z = f["ee_pos"], f["cup_pos"], f["target_pos"], float(f["table_z"])
    a = np.zeros(7)
    if option == "reach":
        goal = cup.copy()
        if np.linalg.norm(ee[:2] - cup[:2]) > 0.01:
            goal[2] = max(ee[2], cup[2] + 0.12)
        a[:3], a[6] = np.clip((goal - ee) / 0.05, -1, 1), -1.0
    elif option == "grasp":
        a[:3], a[6] = np.clip((cup - ee) / 0.05, -1, 1), 1.0
    elif option == "lift":
        a[2], a[6] = 0.5, 1.0
    elif option == "carry":
        goal = np.array([target[0], target[1], table_z + CUP_HALF_HEIGHT + opts.CARRY_HEIGHT])
        a[:3], a[6] = np.clip((goal - cup) / 0.05, -1, 1), 1.0
    elif option == "place":
        goal = np.array([target[0], target[1], table_z + CUP_HALF_HEIGHT])
        a[:3] = 0.6 * np.clip((goal - cup) / 0.05, -1, 1)
        a[6] = -1.0 if cup[2] - goal[2] < 0.008 else 1.0  # a held cup hangs a few degrees tilted
    return a


# --- layout, scene, features ---------------------------------------------------------


def test_feature_layout_is_exact():
    assert LAYOUT.fields == (
        ("ee_pos", 3),
        ("ee_quat", 4),
        ("gripper", 1),
        ("cup_pos", 3),
        ("cup_quat", 4),
        ("target_pos", 3),
        ("context", 1),
        ("grasped", 1),
        ("table_z", 1),
    )
    assert Kinova3Domain.layout is LAYOUT and Kinova3Domain.option_names == OPTIONS


def test_scenes_place_cup_and_target_apart_and_draw_context(sim):
    rng = np.random.default_rng(11)
    contexts = set()
    for _ in range(150):
        sim.new_scene(rng)
        f = view(sim.features())
        assert np.linalg.norm(f["cup_pos"][:2] - f["target_pos"][:2]) >= MIN_SEPARATION - 1e-9
        assert f["table_z"] == pytest.approx(TABLE_OFFSET[2])
        assert f["cup_pos"][2] == pytest.approx(TABLE_OFFSET[2] + CUP_HALF_HEIGHT, abs=2e-3)
        assert f["target_pos"][2] == pytest.approx(TABLE_OFFSET[2], abs=2e-3)
        assert opts.cup_upright(f) and opts.cup_on_table(f)
        assert sim.violations() == ()
        context = int(f["context"])
        contexts.add(context)
        assert sim.m.body_mass[sim.cup_body] == pytest.approx(CUP_MASS[context])
        assert sim.observation().shape == sim.observation_space.shape
        assert sim.observation().dtype == np.float32
    assert contexts == {-1, 0, 1}


def test_observation_ends_with_the_relative_vectors_in_decimetres_then_the_cup_axis(sim):
    from retread.domains.kinova3.simulator import REL_SCALE

    sim.new_scene(np.random.default_rng(3))
    tilted = [np.cos(np.radians(15)), np.sin(np.radians(15)), 0.0, 0.0]  # (w, x, y, z): 30 degrees about x
    sim.set_cup_pose(view(sim.features())["cup_pos"], tilted)
    sim._after_change()
    f, obs = view(sim.features()), sim.observation()
    np.testing.assert_allclose(obs[-9:-6], REL_SCALE * (f["ee_pos"] - f["cup_pos"]), atol=1e-5)
    np.testing.assert_allclose(obs[-6:-3], REL_SCALE * (f["cup_pos"] - f["target_pos"]), atol=1e-5)
    # the cup's up-axis in the world: its z component is the cosine of the tilt the predicates judge
    np.testing.assert_allclose(obs[-3:], [0.0, -np.sin(np.radians(30)), np.cos(np.radians(30))], atol=1e-5)
    assert obs[-1] == pytest.approx(float(opts.cup_axis_cos(f)), abs=1e-5)


def test_reach_shaping_funnels_the_approach_from_above():
    """At the same distance from the grasp point, coming from above is closer than coming from the side."""
    f = np.zeros(LAYOUT.size)
    v = view(f)
    f[LAYOUT.slice("ee_quat")] = EE_DOWN_QUAT
    f[LAYOUT.slice("gripper")] = 1.0
    side, above = f.copy(), f.copy()
    side[LAYOUT.slice("ee_pos")] = [0.1, 0.0, 0.0]
    above[LAYOUT.slice("ee_pos")] = [0.0707, 0.0, 0.0707]
    assert opts.reach_distance(view(above)) < opts.reach_distance(view(side))
    assert opts.reach_distance(v) == pytest.approx(0.0, abs=1e-5)


def test_new_scene_is_reproducible_from_the_rng(sim):
    sim.new_scene(np.random.default_rng(5))
    a = sim.features()
    sim.new_scene(np.random.default_rng(6))
    sim.new_scene(np.random.default_rng(5))
    np.testing.assert_array_equal(a, sim.features())


def test_at_rest_zeroes_the_velocities_and_keeps_the_pose(sim):
    sim.new_scene(np.random.default_rng(7))
    for _ in range(5):
        sim.step(np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    moving = sim.get_state()
    features = sim.features()
    assert np.abs(sim.d.qvel).max() > 1e-3
    sim.set_state(sim.at_rest(moving))
    assert np.abs(sim.d.qvel).max() == 0.0
    np.testing.assert_allclose(sim.features(), features)


def test_feature_conventions(domain, sim):
    rng = np.random.default_rng(12)
    for option in OPTIONS:
        f = view(stage(domain, sim, option, rng))
        assert np.linalg.norm(f["ee_quat"]) == pytest.approx(1.0)
        assert np.linalg.norm(f["cup_quat"]) == pytest.approx(1.0)
        assert f["cup_quat"][0] >= 0.0
        assert 0.0 <= f["gripper"] <= 1.0
        assert f["grasped"] in (0.0, 1.0)
        # ee_quat is (w, x, y, z) of the grip site: its rotation matrix is the site's
        mat = np.empty(9)
        import mujoco

        mujoco.mju_quat2Mat(mat, f["ee_quat"])
        np.testing.assert_allclose(mat, sim.d.site_xmat[sim.site_id], atol=1e-9)
    f = view(stage(domain, sim, "reach", rng))
    assert f["gripper"] > 0.95  # open
    f = view(stage(domain, sim, "lift", rng))
    assert 0.2 < f["gripper"] < 0.6  # closed on the 6 cm cup


def test_grasped_feature_is_robosuites_grasp_check(domain, sim):
    rng = np.random.default_rng(13)
    seen = set()
    for option in OPTIONS:
        for kind in ("origin", "probe"):
            for _ in range(4):
                f = view(stage(domain, sim, option, rng, kind))
                assert bool(f["grasped"]) == sim.robosuite_grasp()
                seen.add(bool(f["grasped"]))
                sim.step(np.r_[np.zeros(6), 1.0])  # and after a step
                assert bool(view(sim.features())["grasped"]) == sim.robosuite_grasp()
    assert seen == {True, False}


# --- Gymnasium ------------------------------------------------------------------------


@pytest.mark.parametrize("option", OPTIONS)
def test_gymnasium_env_checker(option):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(GYM_IDS[option])
    try:
        assert env.unwrapped.option_spec.name == option
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


def test_gymnasium_ids_and_unknown_id():
    assert set(GYM_IDS.values()) == {
        "retread/Kinova3PickPlace-Reach-v0",
        "retread/Kinova3PickPlace-Grasp-v0",
        "retread/Kinova3PickPlace-Lift-v0",
        "retread/Kinova3PickPlace-Carry-v0",
        "retread/Kinova3PickPlace-Place-v0",
    }
    assert all(env_id in gym.registry for env_id in GYM_IDS.values())
    with pytest.raises(gym.error.NameNotFound, match="Did you mean: `Kinova3PickPlace-Reach`"):
        gym.make("retread/Kinova3PickPlace-Reech-v0")


def test_unknown_option_names_the_choices(domain):
    with pytest.raises(RetreadError, match="did you mean 'reach'"):
        domain.spec("reech")
    with pytest.raises(RetreadError, match="choose from"):
        domain.origin_stager("push")


# --- predicates -------------------------------------------------------------------------


def _jittered_batch(rows, rng, copies=40):
    """Perturb real feature vectors around the predicate boundaries."""
    base = np.repeat(np.asarray(rows), copies, axis=0)
    out = base.copy()
    n = len(out)
    s = LAYOUT.slice
    out[:, s("ee_pos")] += rng.normal(0, 0.01, (n, 3))
    out[:, s("cup_pos")] += rng.normal(0, 0.01, (n, 3))
    out[:, s("target_pos")][:, :2] += rng.normal(0, 0.01, (n, 2))
    for field in ("ee_quat", "cup_quat"):
        q = out[:, s(field)] + rng.normal(0, 0.05, (n, 4))
        out[:, s(field)] = q / np.linalg.norm(q, axis=1, keepdims=True)
    out[:, s("gripper")] = np.clip(out[:, s("gripper")] + rng.normal(0, 0.1, (n, 1)), 0, 1)
    flip = rng.uniform(size=n) < 0.1
    out[flip, s("grasped")] = 1.0 - out[flip, s("grasped")]
    return np.vstack([base, out])


def _placed_rows(domain, sim, rng, n=10):
    """Cup standing on the target, gripper open above it: the place TERM set."""
    rows = []
    for _ in range(n):
        f = view(stage(domain, sim, "reach", rng)).array.copy()
        cup = LAYOUT.slice("cup_pos")
        f[cup][:2] = f[LAYOUT.slice("target_pos")][:2] + rng.uniform(-0.02, 0.02, 2)
        rows.append(f)
    return rows


def test_term_implies_next_init_on_feature_batches(domain, sim):
    rng = np.random.default_rng(14)
    rows = []
    for option in OPTIONS:
        for kind in ("origin", "probe"):
            rows += [stage(domain, sim, option, rng, kind) for _ in range(6)]
    rows += _placed_rows(domain, sim, rng)
    batch = _jittered_batch(rows, rng)
    f = view(batch)
    for i, option in enumerate(OPTIONS):
        term = domain.spec(option).holds("term", f)
        assert term.sum() >= 20, f"too few {option} TERM rows to test"
        if i + 1 < len(OPTIONS):
            nxt = domain.spec(OPTIONS[i + 1]).holds("init", f)
            assert np.all(nxt[term]), f"TERM({option}) does not imply INIT({OPTIONS[i + 1]})"
    # reach TERM is exactly grasp INIT, lift TERM carry INIT, carry TERM place INIT
    for a, b in (("reach", "grasp"), ("lift", "carry"), ("carry", "place")):
        np.testing.assert_array_equal(domain.spec(a).holds("term", f), domain.spec(b).holds("init", f))


def test_carry_keeps_going_when_the_held_cup_dips_below_where_lift_stops(domain, sim):
    """Lift's TERM stops at LIFT_HEIGHT, carry's INIT: carry's maintenance must not end it for a millimetre's dip."""
    from retread.domains.kinova3.constants import CARRY_MAINTAIN_HEIGHT

    features = stage(domain, sim, "carry", np.random.default_rng(16))
    spec = domain.spec("carry")

    def sunk_to(height):
        f = features.copy()
        dz = height - opts.cup_height(view(f))
        f[LAYOUT.slice("cup_pos")][2] += dz
        f[LAYOUT.slice("ee_pos")][2] += dz
        return view(f)

    dipped = sunk_to(LIFT_HEIGHT - 0.005)
    assert not spec.holds("init", dipped) and spec.holds("maintain", dipped)
    assert not spec.holds("maintain", sunk_to(CARRY_MAINTAIN_HEIGHT - 0.005))  # down near the table
    released = sunk_to(LIFT_HEIGHT).array.copy()
    released[LAYOUT.slice("grasped")] = 0.0
    assert spec.holds("maintain", view(released))  # a pad's contact lost for a step, the fingers still closed on it
    released[LAYOUT.slice("gripper")] = 1.0
    assert not spec.holds("maintain", view(released))


@pytest.mark.parametrize("option", ["reach", "grasp"])
def test_a_cup_a_finger_leans_past_upright_keeps_reach_and_grasp_going(domain, sim, option):
    """Leaned past UPRIGHT_DEG but standing, the cup rights itself when the finger moves on: reach and grasp go on;
    past STANDING_DEG they end. Neither INIT nor TERM accepts a leaning cup."""
    from retread.domains.kinova3.constants import STANDING_DEG, UPRIGHT_DEG

    features = stage(domain, sim, option, np.random.default_rng(19))
    spec = domain.spec(option)

    def leaned(degrees):
        f = features.copy()
        half = np.radians(degrees) / 2
        f[LAYOUT.slice("cup_quat")] = [np.cos(half), np.sin(half), 0.0, 0.0]
        return view(f)

    between = leaned((UPRIGHT_DEG + STANDING_DEG) / 2)
    assert spec.holds("maintain", leaned(0.0)) and spec.holds("maintain", between)
    assert not spec.holds("init", between) and not spec.holds("term", between)
    assert not spec.holds("maintain", leaned(STANDING_DEG + 2))


@pytest.mark.parametrize("option", ["lift", "carry"])
def test_a_held_cup_stays_held_while_a_pad_contact_flickers(domain, sim, option):
    """Fingers closed on the cup at the grip site hold it, contact or not; open, closed on nothing, or with the cup
    slipped out of the hand, they do not."""
    features = stage(domain, sim, option, np.random.default_rng(18))
    spec = domain.spec(option)
    flicker = features.copy()
    flicker[LAYOUT.slice("grasped")] = 0.0
    assert spec.holds("maintain", view(flicker))
    for name, value in (("gripper", 1.0), ("gripper", 0.05)):
        lost = flicker.copy()
        lost[LAYOUT.slice(name)] = value
        assert not spec.holds("maintain", view(lost))
    slipped = flicker.copy()
    slipped[LAYOUT.slice("cup_pos")][2] -= 0.03
    assert not spec.holds("maintain", view(slipped))


def test_the_homing_rotation_is_scipys_without_importing_it():
    from scipy.spatial.transform import Rotation

    from retread.domains.kinova3 import rotation_to

    quats = np.random.default_rng(0).normal(size=(200, 2, 4))
    for q, goal in quats / np.linalg.norm(quats, axis=2, keepdims=True):
        expected = (Rotation.from_quat(goal, scalar_first=True) * Rotation.from_quat(q, scalar_first=True).inv()).as_rotvec()
        assert np.allclose(rotation_to(q, goal), expected, atol=1e-9)


def test_after_a_failure_the_hand_lets_go_and_goes_home_unless_it_holds_the_cup(domain, sim):
    """Before a replan, with nothing in hand, the gripper opens and the hand goes home, straight up first while it is
    below the cup's top (a finger leaning the cup lets go of it); a held cup is kept, contact flicker or not."""
    from retread.domains.kinova3 import HOME_EE_POS, HOME_REACHED
    from retread.planning.executor import SETTLE_STEPS

    free = stage(domain, sim, "grasp", np.random.default_rng(20))  # the open hand around the cup
    action = domain.settle_action(free)
    assert action[6] < 0 and action[2] > 0 and np.allclose(action[:2], 0.0)  # gripper open; up, not across
    held = stage(domain, sim, "lift", np.random.default_rng(20))
    assert domain.settle_action(held) is None
    held[LAYOUT.slice("grasped")] = 0.0
    assert domain.settle_action(held) is None  # fingers still closed on it

    rng = np.random.default_rng(21)
    for _ in range(3):  # from anywhere over the table, tilted and turned: home within the executor's settle steps
        stage(domain, sim, "reach", rng, kind="probe")
        for steps in range(SETTLE_STEPS):
            action = domain.settle_action(sim.features())
            if action is None:
                break
            sim.step(action)
        view = LAYOUT.view(sim.features()[None])
        assert action is None and np.linalg.norm(view["ee_pos"][0] - HOME_EE_POS) < HOME_REACHED[0], steps
        assert domain.spec("reach").holds("init", view)[0]


def test_place_is_trained_to_hold_the_cup_until_it_is_on_the_table(domain, sim):
    """Letting go in the air breaks place's training constraint, not its definition: a cup dropped upright on the
    target is still placed, so the sets the zoo recorded keep their meaning."""
    features = stage(domain, sim, "place", np.random.default_rng(17))
    spec = domain.spec("place")
    released = features.copy()
    released[LAYOUT.slice("grasped")] = 0.0
    set_down = released.copy()
    dz = -opts.cup_height(view(set_down))
    set_down[LAYOUT.slice("cup_pos")][2] += dz
    set_down[LAYOUT.slice("ee_pos")][2] += dz
    for row, careful in ((features, True), (released, False), (set_down, True)):  # held, let go ~10 cm up, set down
        assert bool(spec.training_constraint(view(row))) is careful
        assert spec.holds("maintain", view(row))


def test_predicates_are_vectorised(domain, sim):
    rng = np.random.default_rng(15)
    batch = _jittered_batch([stage(domain, sim, o, rng) for o in OPTIONS], rng, copies=10)
    f = view(batch)
    for option in OPTIONS:
        spec = domain.spec(option)
        for condition in ("init", "term", "maintain"):
            whole = spec.holds(condition, f)
            assert whole.shape == (len(batch),) and whole.dtype == bool
            singles = np.array([bool(spec.holds(condition, view(row))) for row in batch])
            np.testing.assert_array_equal(whole, singles)
        dist = np.asarray(spec.distance(f))
        assert dist.shape == (len(batch),) and np.all(dist >= 0)
        np.testing.assert_allclose(dist[:5], [float(spec.distance(view(row))) for row in batch[:5]])


def test_facts_match_predicates(domain, sim):
    rng = np.random.default_rng(16)
    rows = [stage(domain, sim, o, rng) for o in OPTIONS] + _placed_rows(domain, sim, rng, 3)
    expected = {
        "near": lambda f: opts.near(f) | opts.holding(f),  # a held cup is near: the planner needs holding => near
        "holding": opts.holding,
        "lifted": opts.lifted,
        "above_target": opts.above_target,
        "placed": opts.placed,
    }
    seen = {k: False for k in expected}
    for row in rows:
        facts = domain.facts(row)
        assert set(facts) == set(expected)
        for name, predicate in expected.items():
            assert facts[name] == bool(predicate(view(row)))
            seen[name] |= facts[name]
        if facts["holding"]:  # a replan from a held cup continues the plan instead of finding the facts inconsistent
            assert htn.plan("pick_place", facts)[0].option in ("lift", "carry", "place")
    assert all(seen.values()), seen


# --- physical chaining ---------------------------------------------------------------------


def test_scripted_chain_reaches_each_next_init(domain, sim):
    """Scripted reach -> grasp -> lift -> carry -> place: every TERM state reached satisfies the next INIT."""
    envs = {o: domain.make_env(o, sim=sim) for o in OPTIONS}
    successes = 0
    for episode in range(2):
        for i, option in enumerate(OPTIONS):
            env = envs[option]
            _, info = env.reset(seed=200 + episode) if i == 0 else env.reset(options={"start": Continue()})
            assert info["init_holds"], f"{option} INIT fails after the previous TERM"
            for _ in range(env.horizon):
                _, _, terminated, truncated, info = env.step(scripted_action(option, sim.features()))
                if terminated or truncated:
                    break
            assert info["is_success"], f"{option}: {info['violation']} after {info['steps']} steps"
            if i + 1 < len(OPTIONS):
                assert domain.spec(OPTIONS[i + 1]).holds("init", view(info["features"]))
            successes += 1
    assert successes == 2 * len(OPTIONS)


# --- stagers ----------------------------------------------------------------------------------


def _check_stager(domain, sim, option, kind, n, seed):
    rng = np.random.default_rng(seed)
    spec = domain.spec(option)
    bad = []
    for i in range(n):
        f = stage(domain, sim, option, rng, kind)
        violations = sim.violations()
        if not spec.holds("init", view(f)) or violations:
            bad.append((i, violations, dict(zip(LAYOUT.column_names, np.round(f, 3)))))
    assert not bad, f"{option} {kind} stager: {len(bad)}/{n} states outside INIT, e.g. {bad[:2]}"


# Staging costs ~1-5 ms (open hand) and ~10 ms (cup in hand: one settle step), so every origin
# stager gets the 1000 samples; probes get 200 here and 1000 in the slow test.


@pytest.mark.parametrize("option", OPTIONS)
def test_origin_stager_yields_init_states(domain, sim, option):
    _check_stager(domain, sim, option, "origin", 1000, seed=100 + OPTIONS.index(option))


@pytest.mark.parametrize("option", OPTIONS)
def test_probe_stager_yields_init_states(domain, sim, option):
    _check_stager(domain, sim, option, "probe", 200, seed=400 + OPTIONS.index(option))


@pytest.mark.slow
@pytest.mark.parametrize("option", OPTIONS)
def test_probe_stager_1000_samples(domain, sim, option):
    _check_stager(domain, sim, option, "probe", 1000, seed=500 + OPTIONS.index(option))


def test_probe_is_broader_than_origin(domain, sim):
    """The probe sampler covers more of INIT than the origin sampler (here: ee positions / cup heights)."""
    rng = np.random.default_rng(17)
    for option, field in (("reach", "ee_pos"), ("grasp", "ee_pos"), ("carry", "cup_pos"), ("place", "cup_pos")):
        origin = np.array([view(stage(domain, sim, option, rng))[field] for _ in range(12)])
        probe = np.array([view(stage(domain, sim, option, rng, "probe"))[field] for _ in range(12)])
        assert probe.std(axis=0).sum() > origin.std(axis=0).sum(), option


# --- constraint violations ---------------------------------------------------------------------


class _LowOverTable(StartDistribution):
    """Open gripper 3 cm above the table, away from the cup."""

    def stage(self, env, rng):
        sim = env.sim
        from retread.domains.kinova3.staging import gripper_down, stage_open_hand

        cup = sim.features()[LAYOUT.slice("cup_pos")]
        xy = np.array(TABLE_OFFSET[:2]) + np.array([0.0, -0.25 if cup[1] > 0 else 0.25])
        stage_open_hand(sim, [xy[0], xy[1], TABLE_OFFSET[2] + 0.03], gripper_down())


def test_driving_into_the_table_is_a_collision(domain, sim):
    env = domain.make_env("reach", sim=sim, start=_LowOverTable())
    env.reset(seed=1)
    for _ in range(10):
        _, _, terminated, truncated, info = env.step(np.array([0, 0, -1, 0, 0, 0, -1], dtype=np.float32))
        if terminated:
            break
    assert terminated and not truncated
    assert info["violation"] == "collision" and not info["is_success"]
    assert any("table" in pair[0] + pair[1] for pair in sim.contacts())


def test_tipped_cup_ends_the_episode(domain, sim):
    env = domain.make_env("reach", sim=sim)
    env.reset(seed=2)
    f = view(sim.features())
    lying = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])  # 90 deg about x
    sim.set_cup_pose([f["cup_pos"][0], f["cup_pos"][1], f["table_z"] + CUP_RADIUS + 1e-3], lying)
    sim.finish_staging()
    _, _, terminated, _, info = env.step(np.r_[np.zeros(6), -1.0].astype(np.float32))
    assert terminated and info["violation"] == "cup_tipped" and not info["is_success"]


def test_full_cup_may_tilt_less(domain, sim):
    rng = np.random.default_rng(3)
    tilt = np.radians(50)
    quat = np.array([np.cos(tilt / 2), np.sin(tilt / 2), 0.0, 0.0])
    for context, tipped in ((-1, False), (0, False), (1, True)):
        sim.new_scene(rng)
        sim.env.set_contents(context)
        f = view(sim.features())
        sim.set_cup_pose([f["cup_pos"][0], f["cup_pos"][1], f["table_z"] + 0.1], quat)
        sim.finish_staging()
        assert ("cup_tipped" in sim.violations()) == tipped, context


def test_cup_off_the_table_ends_the_episode(domain, sim):
    env = domain.make_env("reach", sim=sim)
    env.reset(seed=4)
    sim.set_cup_pose([TABLE_OFFSET[0] + 0.4 + 0.45, 0.0, 0.05], [1.0, 0.0, 0.0, 0.0])  # on the floor, beyond the margin
    sim.finish_staging()
    _, _, terminated, _, info = env.step(np.r_[np.zeros(6), -1.0].astype(np.float32))
    assert terminated and info["violation"] == "cup_off_table" and not info["is_success"]
    # below the table top but within the xy margin is off the table too
    env.reset(seed=4)
    sim.set_cup_pose([TABLE_OFFSET[0] + 0.5, 0.0, 0.05], [1.0, 0.0, 0.0, 0.0])
    sim.finish_staging()
    assert "cup_off_table" in sim.violations()


def test_fingers_on_the_cup_are_not_a_collision(domain, sim):
    rng = np.random.default_rng(18)
    for option in ("lift", "carry", "place"):
        stage(domain, sim, option, rng)
        assert view(sim.features())["grasped"] == 1.0
        assert "collision" not in sim.violations()


# --- state ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("option", OPTIONS)
def test_restore_replays_the_same_trajectory(domain, sim, option):
    rng = np.random.default_rng(20 + OPTIONS.index(option))
    stage(domain, sim, option, rng)
    for a in rng.uniform(-1, 1, (3, 7)):  # mid-motion: velocities, gripper command, controller goals set
        sim.step(a)
    state = sim.get_state()
    start_features = sim.features()
    actions = rng.uniform(-1, 1, (30, 7))
    first = []
    for a in actions:
        sim.step(a)
        first.append(np.r_[sim.features(), sim.observation()])
    sim.new_scene(rng)  # scramble everything, including the target and the cup mass
    sim.set_state(state)
    np.testing.assert_allclose(sim.features(), start_features, atol=1e-9, rtol=0)
    again = []
    for a in actions:
        sim.step(a)
        again.append(np.r_[sim.features(), sim.observation()])
    np.testing.assert_allclose(np.array(again), np.array(first), atol=1e-9, rtol=0)


def test_a_step_derives_what_a_full_forward_does(domain, sim):
    """After a step only positions and contacts are recomputed (mj_kinematics + mj_collision); features, constraint
    checks and observation are those of a full mj_forward of the same state, and the trajectory is the same."""
    import mujoco

    rng = np.random.default_rng(24)
    for option in OPTIONS:
        stage(domain, sim, option, rng)
        for a in rng.uniform(-1, 1, (8, 7)):
            sim.step(a)
            stepped = sim.features(), sim.violations(), sim.observation(), sim.get_state(), sim.contacts()
            mujoco.mj_forward(sim.m, sim.d)
            sim._dirty = True
            forwarded = sim.features(), sim.violations(), sim.observation(), sim.get_state(), sim.contacts()
            assert forwarded[4] == stepped[4]  # the same contacts, at the same distances
            np.testing.assert_array_equal(forwarded[0], stepped[0])
            assert forwarded[1] == stepped[1]
            np.testing.assert_array_equal(forwarded[2], stepped[2])
            np.testing.assert_array_equal(forwarded[3], stepped[3])


def test_state_restores_into_another_simulator(domain, sim):
    rng = np.random.default_rng(21)
    stage(domain, sim, "carry", rng)
    state = sim.get_state()
    actions = rng.uniform(-1, 1, (20, 7))
    mine = []
    for a in actions:
        sim.step(a)
        mine.append(sim.features())
    other = domain.make_simulator(seed=99)
    try:
        other.set_state(state)
        theirs = []
        for a in actions:
            other.step(a)
            theirs.append(other.features())
        # staging depends on the rng only, not on the simulator's history (grasp calibration included)
        staged = {}
        for name, s in (("fixture", sim), ("fresh", other)):
            staged[name] = [stage(domain, s, option, np.random.default_rng(7)) for option in OPTIONS]
    finally:
        other.close()
    np.testing.assert_allclose(np.array(theirs), np.array(mine), atol=1e-9, rtol=0)
    np.testing.assert_array_equal(np.array(staged["fixture"]), np.array(staged["fresh"]))


def test_state_carries_controller_and_scene(domain, sim):
    rng = np.random.default_rng(22)
    stage(domain, sim, "place", rng)
    sim.step(np.array([0.3, -0.2, 0.1, 0.05, 0.0, 0.1, 1.0]))
    state = sim.get_state()
    goal, grip = sim.arm_controller.goal_pos.copy(), np.array(sim.gripper_model.current_action).copy()
    target, context = sim.features()[LAYOUT.slice("target_pos")], sim.contents
    sim.new_scene(rng)
    sim.set_state(state)
    np.testing.assert_array_equal(sim.arm_controller.goal_pos, goal)
    np.testing.assert_array_equal(np.broadcast_to(sim.gripper_model.current_action, (2,)), np.broadcast_to(grip, (2,)))
    np.testing.assert_array_equal(sim.features()[LAYOUT.slice("target_pos")], target)
    assert sim.contents == context and sim.m.body_mass[sim.cup_body] == CUP_MASS[context]


def test_set_state_rejects_foreign_states(sim):
    state = sim.get_state()
    other_model = state.copy()
    other_model[2] += 1  # nq
    with pytest.raises(ValueError, match="different MuJoCo model"):
        sim.set_state(other_model)
    other_signature = state.copy()
    other_signature[7] += 1
    with pytest.raises(ValueError, match="different MuJoCo model"):
        sim.set_state(other_signature)
    with pytest.raises(ValueError, match="not a Kinova3 simulator state"):
        sim.set_state(np.zeros(40))
    with pytest.raises(ValueError, match="truncated or corrupt"):
        sim.set_state(state[:-3])
    sim.set_state(state)  # the real one still restores


# --- episodes ------------------------------------------------------------------------------------


@pytest.mark.parametrize("option", OPTIONS)
def test_random_policy_smoke(domain, sim, option):
    """Random actions: observations, rewards and violations stay in range, and every episode ends (a short
    horizon makes at least two end in 40 steps) with what the trainer records and for a reason it names."""
    horizon = 15
    env = domain.make_env(option, sim=sim, horizon=horizon)
    obs, info = env.reset(seed=7)
    assert env.observation_space.contains(obs) and info["init_holds"]
    env.action_space.seed(7)
    rng = np.random.default_rng(7)
    ends, t = 0, 0
    for _ in range(40):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        t += 1
        assert env.observation_space.contains(obs)
        assert np.isfinite(reward)
        if info["violation"] is None:
            # -tanh(dist)^2, + TERM bonus, + potential-based progress: a step moves the shaping distance by
            # at most ~0.15 (5 cm of OSC motion plus the gripper and tilt terms)
            slack = env.option_spec.progress_weight * 0.15
            assert -1.0 - slack <= reward <= TERM_BONUS + slack
        assert info["violation"] in (None, "maintenance", "collision", "cup_tipped", "cup_off_table")
        if terminated or truncated:
            ends += 1
            assert {"start_state", "end_state", "start_features", "steps"} <= set(info) and info["steps"] == t
            assert terminated == (info["is_success"] or info["violation"] is not None)
            assert truncated == (not terminated and t == horizon)
            env.reset(seed=int(rng.integers(1 << 30)))
            t = 0
        assert t < horizon
    assert ends >= 40 // horizon


def test_episode_start_state_restores_to_the_start_features(domain, sim):
    env = domain.make_env("lift", sim=sim)
    env.reset(seed=8)
    start = env.episode_start
    for _ in range(5):
        env.step(env.action_space.sample())
    sim.set_state(start.state)
    np.testing.assert_array_equal(sim.features(), start.features)


# --- logging ---------------------------------------------------------------------------------------


def test_import_and_reset_print_nothing():
    code = (
        "import numpy as np\n"
        "from retread.domains.kinova3 import Kinova3Domain\n"
        "env = Kinova3Domain().make_env('grasp')\n"
        "env.reset(seed=0)\n"
        "env.step(np.zeros(7, dtype=np.float32))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "" and out.stderr == ""


def test_building_and_resetting_in_process_prints_nothing(domain, capfd):
    env = domain.make_env("lift")
    env.reset(seed=0)
    env.step(np.zeros(7, dtype=np.float32))
    env.close()
    out, err = capfd.readouterr()
    assert out == "" and err == ""


# --- the shipped zoo ---------------------------------------------------------------


@pytest.mark.parametrize("option", OPTIONS)
def test_shipped_option_verifies_and_loads_with_the_recorded_spaces(domain, sim, option):
    """Every shipped Kinova3 option: hashes verified, converged >= 95 % on >= 1000 rollouts, spaces as recorded."""
    from retread.skills.zoo import read_entry

    path = domain.zoo_dir / option
    if not (path / "manifest.json").exists():
        pytest.skip(f"not trained yet: retread train {option} --domain kinova3")
    entry = read_entry(path)  # verifies every file's SHA-256
    manifest = entry.manifest
    assert manifest["converged"] and manifest["success_own_origin"]["rate"] >= 0.95
    assert manifest["success_own_origin"]["n"] >= 1000
    assert {"robosuite", "mujoco", "stable-baselines3", "torch"} <= set(manifest["versions"])
    model = entry.model(observation_space=sim.observation_space, action_space=sim.action_space)
    # the options trained before the observation grew its last values (the cup's up-axis) see its leading part
    assert model.observation_space == leading_space(sim.observation_space, width(model.observation_space))
    assert model.action_space == sim.action_space
    result = entry.sample_set("result")
    success = result.extras["success"].astype(bool)
    assert len(result) >= 1000 and domain.spec(option).holds("term", result.view())[success].all()


def test_oracle_embedding_sees_cup_tilt_not_cup_yaw(domain):
    """The competence model's tilt input must not confuse a yawed upright cup with a tilted one."""
    from retread.domains.kinova3.staging import mat2quat, rot_axis, rot_z

    def embed(cup_mat):
        f = np.zeros(LAYOUT.size)
        LAYOUT.view(f)["cup_quat"][:] = mat2quat(cup_mat)
        return domain.oracle_embedding(LAYOUT.view(f))[0]

    upright, yawed, tilted = embed(np.eye(3)), embed(rot_z(np.pi / 2)), embed(rot_axis((1.0, 0.0, 0.0), np.radians(20)))
    assert np.allclose(upright, yawed)
    assert not np.allclose(upright, tilted)


def test_in_hand_pose_reads_the_shift_and_the_swing_a_stager_holds_the_cup_with(domain, sim):
    """Staged off the calibrated grasp (shifted along the pads' width, swung about their axis), the cup settles held
    and :func:`in_hand_pose` reads back the shift and the swing; the calibrated grasp reads as centred and straight.
    The oracle's in-hand columns are zero for an open hand."""
    from retread.domains.kinova3 import staging

    def hold(in_hand):
        sim.new_scene(np.random.default_rng(3))
        staging._hold_at(sim, staging._cup_xy(sim), 0.15, 0.3, in_hand=in_hand)
        offset, axis = opts.in_hand_pose(view(sim.features()))
        return bool(view(sim.features())["grasped"] > 0.5), offset, axis

    held, calibrated_offset, straight = hold(None)
    assert held and np.abs(straight).max() < 0.02
    held, offset, axis = hold((np.array([0.0, 0.01, 0.0]), np.radians([20.0, 0.0, 0.0])))
    assert held
    assert offset[1] - calibrated_offset[1] == pytest.approx(0.01, abs=0.004)
    assert abs(axis[1]) == pytest.approx(np.sin(np.radians(20.0)), abs=0.06) and abs(axis[0]) < 0.05
    assert not np.allclose(domain.oracle_embedding(view(sim.features()))[0, -5:], 0.0)
    stage(domain, sim, "grasp", np.random.default_rng(4))  # an open hand over the cup holds nothing
    assert np.allclose(domain.oracle_embedding(view(sim.features()))[0, -5:], 0.0)


@pytest.mark.parametrize("option", ("lift", "carry", "place"))
def test_cup_in_hand_probes_cover_the_in_hand_poses_a_chain_hands_over(domain, option):
    """The probes of each cup-in-hand option reach as far off the calibrated grasp as the chain's real hand-overs
    (the chain-finetuned lift's and carry's training starts: ends of live runs of the plan before them)."""
    from retread.adaptation.library import Library
    from retread.skills.rollout import SOURCE_CODES

    library = Library.of(domain)
    chain = {"lift": "lift-chain-finetune-53b99f", "carry": "carry-chain-finetune-4d9166", "place": "carry-chain-finetune-4d9166"}[option]
    if not (library.has(option) and library.has(chain.split("-")[0], chain)):
        pytest.skip(f"needs the shipped {option} and {chain}")
    handed = library.record(chain.split("-")[0], chain)
    starts = handed.origin.view() if option != "place" else handed.successful_ends().view()
    episodes = library.record(option).episodes
    probes = LAYOUT.view(episodes.features[episodes.extras["source"] == SOURCE_CODES["probe"]])
    (chain_offset, chain_axis), (probe_offset, probe_axis) = opts.in_hand_pose(starts), opts.in_hand_pose(probes)
    assert np.percentile(np.abs(probe_axis[:, 1]), 99) >= np.percentile(np.abs(chain_axis[:, 1]), 95)
    # along the pads' width and the approach (the pads clamp the third); not the approach for lift: 5 % of the cups
    # grasp hands lift sit over 7 mm deeper in the hand than the calibrated grasp, and no staged grasp settles there
    # (closing the fingers for real included: 3.5 mm at most)
    for axis in (1, 2) if option != "lift" else (1,):
        spread = np.percentile(probe_offset[:, axis], [1, 99])
        assert spread[0] <= np.percentile(chain_offset[:, axis], 5) and spread[1] >= np.percentile(chain_offset[:, axis], 95)


def test_place_probes_start_from_a_settled_grip(domain, sim):
    """Place's probes hold the cup :data:`SETTLED_GRIP_STEPS` before they start, as long as a real grasp has held it
    where carry hands over: by then the closing fingers have nearly stopped, where a grip staged and started at
    once still closes on the cup for tens of steps."""
    from retread.domains.kinova3.staging import stage_holding

    def closing():  # how far the fingers close in the next 5 control steps
        before = float(view(sim.features())["gripper"])
        sim.settle(5, gripper=1.0)
        return before - float(view(sim.features())["gripper"])

    rng = np.random.default_rng(23)
    stage(domain, sim, "place", rng, "probe")
    settled = closing()
    cup, (_, ee_mat) = sim.d.xpos[sim.cup_body].copy(), sim.ee_pose()
    stage_holding(sim, cup, ee_mat)
    assert abs(settled) < 0.4 * closing()


def test_carry_probes_reach_where_lift_hands_over(domain, sim):
    """Some of carry's probes start where lift really ends, which the broad ones never do: the cup just lifted
    over where the scene put it, the hand tilted past the broad probes' 10 deg (lift's own ends tilt it ~10 deg)."""
    rng = np.random.default_rng(5)
    handed_over = 0
    for _ in range(12):
        sim.new_scene(rng)
        scene_cup = sim.d.xpos[sim.cup_body][:2].copy()
        domain.probe_stager("carry")(sim, rng)
        f = view(sim.features())
        bottom = float(f["cup_pos"][2] - f["table_z"]) - CUP_HALF_HEIGHT
        tilt = np.degrees(np.arccos(np.clip(float(opts.ee_down_cos(f)), -1.0, 1.0)))
        over_the_cup = np.linalg.norm(f["cup_pos"][:2] - scene_cup) < 0.025
        handed_over += bool(over_the_cup and bottom < LIFT_HEIGHT + 0.045 and tilt > 10.5)
    assert handed_over >= 2


def test_holding_staged_from_the_arms_own_joints_keeps_its_posture(domain, sim):
    """``q_seed``: IK from where the arm is keeps its posture, where IK from home takes home's (the re-grip and the
    re-stage of benchmarks/handover_restaging.py)."""
    from retread.domains.kinova3.staging import stage_holding

    stage(domain, sim, "carry", np.random.default_rng(31))
    cup, (ee_pos, ee_mat) = sim.d.xpos[sim.cup_body].copy(), sim.ee_pose()
    # the same hand pose in another posture: IK from turned upper-arm and forearm joints, not pulled back to home
    joints = sim.d.qpos[sim.arm_qpos].copy()
    other = sim.solve_ik(ee_pos, ee_mat, joints + np.array([0.0, 0.0, 1.2, 0.0, -0.5, 0.0, 0.0]), iters=200, null_gain=0.0)[0]
    moved = {}
    for seed in ("own", "home"):
        sim.d.qpos[sim.arm_qpos] = other
        sim.finish_staging()
        stage_holding(sim, cup, ee_mat, q_seed=other if seed == "own" else None)
        moved[seed] = np.abs(sim.d.qpos[sim.arm_qpos] - other).max()
    assert moved["own"] < 0.05 and moved["home"] > 0.3, moved


def test_place_probes_cover_where_carry_really_ends(domain):
    """Place's competence data reaches as high and as tilted as carry's real ends (else the oracle extrapolates)."""
    from retread.adaptation.library import Library
    from retread.skills.rollout import SOURCE_CODES

    library = Library.of(domain)
    if not (library.has("carry") and library.has("place")):
        pytest.skip("needs the shipped carry and place: retread train carry / place --domain kinova3")
    ends = library.record("carry").result.view()
    episodes = library.record("place").episodes
    probes = LAYOUT.view(episodes.features[episodes.extras["source"] == SOURCE_CODES["probe"]])
    assert np.percentile(opts.cup_height(probes), 99) >= np.percentile(opts.cup_height(ends), 95)
    assert np.percentile(opts.cup_axis_cos(probes), 1) <= np.percentile(opts.cup_axis_cos(ends), 5)
