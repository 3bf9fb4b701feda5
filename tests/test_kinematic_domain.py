"""The kinematic tabletop domain: API, predicates, physics and the non-composable pairs."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from retread.domains import env_id, get_domain
from retread.domains.base import StatePool
from retread.domains.kinematic import KinematicDomain
from retread.domains.kinematic.options import LAYOUT
from retread.domains.kinematic.simulator import OBS, REL_SCALE, KinematicSimulator, wrap_half_pi
from retread.errors import RetreadError

OPTIONS = KinematicDomain.option_names
PAIRS = list(zip(OPTIONS[:-1], OPTIONS[1:]))


@pytest.fixture(scope="module")
def domain():
    return get_domain("kinematic")


# --- scripted controllers (hand-coded policies on the observation) ---------------


def _clip(x):
    return float(np.clip(x, -1.0, 1.0))


def _toward(err, gain=1 / 0.02):
    return [_clip(-e * gain) for e in err]


def _obs(o, name):
    """An observation entry in metres (relative vectors are observed in REL_SCALE units)."""
    relative = "-" in name and not name.startswith(("sin", "cos"))
    return float(o[OBS[name]]) / (REL_SCALE if relative else 1.0)


def _ee_cup_dyaw(o):  # wrap_{pi/2}(psi - psi_c) from its sin/cos of twice the angle
    return 0.5 * math.atan2(_obs(o, "sin_2(psi-psi_c)"), _obs(o, "cos_2(psi-psi_c)"))


def _cup_target_dyaw(o):
    return 0.5 * math.atan2(_obs(o, "sin_2(psi_c-psi_t)"), _obs(o, "cos_2(psi_c-psi_t)"))


def reach_policy(o):
    err = [_obs(o, "ee-cup_x"), _obs(o, "ee-cup_y"), _obs(o, "ee-cup_z") - 0.045]
    return np.array(_toward(err) + [0.0, 1.0], dtype=np.float32)


def make_grasp_policy(rotate: bool):
    def policy(o):
        ex, ey = _obs(o, "ee-cup_x"), _obs(o, "ee-cup_y")
        ez = _obs(o, "ee-cup_z") - 0.045
        dyaw = _ee_cup_dyaw(o) if rotate else 0.0
        if math.hypot(ex, ey) > 0.004 or abs(ez) > 0.01 or abs(dyaw) > 0.05:
            return np.array(_toward([ex, ey, ez]) + [_clip(-dyaw / 0.2), 1.0], dtype=np.float32)
        return np.array([0, 0, 0, 0, -1.0], dtype=np.float32)  # hold still and close

    return policy


def lift_policy(o):
    return np.array([0, 0, 1.0, 0, -1.0], dtype=np.float32)


def carry_policy(o):
    err = [_obs(o, "cup-target_x"), _obs(o, "cup-target_y"), _obs(o, "cup_z") - 0.15]
    return np.array(_toward(err) + [0.0, -1.0], dtype=np.float32)


def make_place_policy(rotate: bool):
    def policy(o):
        ex, ey = _obs(o, "cup-target_x"), _obs(o, "cup-target_y")
        dyaw = _cup_target_dyaw(o) if rotate else 0.0
        turn = _clip(-dyaw / 0.2)
        if _obs(o, "cup_z") > 0.015 or abs(dyaw) > 0.05:  # descend and turn at once: place has 15 steps
            return np.array(_toward([ex, ey]) + [-1.0, turn, -1.0], dtype=np.float32)
        return np.array([0, 0, 0, 0, 1.0], dtype=np.float32)  # low enough: let go

    return policy


SCRIPTS = {
    "reach": reach_policy,
    "grasp": make_grasp_policy(rotate=False),
    "lift": lift_policy,
    "carry": carry_policy,
    "place": make_place_policy(rotate=False),
}


def run_episode(env, policy, **reset_kwargs):
    obs, _ = env.reset(**reset_kwargs)
    while True:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        if terminated or truncated:
            return info


def success_rate(env, policy, n, seed=0, options=None):
    infos = [run_episode(env, policy, seed=seed + i, options=options) for i in range(n)]
    return np.mean([i["is_success"] for i in infos]), infos


# --- API ----------------------------------------------------------------------------


def test_registry_and_errors(domain):
    assert isinstance(domain, KinematicDomain)
    assert domain.option_names == ("reach", "grasp", "lift", "carry", "place")
    assert LAYOUT.field_names == (
        "ee_pos", "ee_quat", "gripper", "cup_pos", "cup_quat", "target_pos",
        "context", "grasped", "table_z", "cup_target_yaw", "ee_cup_yaw", "tipped",
    )  # fmt: skip
    with pytest.raises(RetreadError, match="did you mean 'grasp'"):
        domain.spec("grsp")
    sim = domain.make_simulator(0)
    assert sim.observation().dtype == np.float32 and sim.observation().shape == (28,)
    assert sim.features().dtype == np.float64 and sim.features().shape == (LAYOUT.size,)


@pytest.mark.parametrize("option", OPTIONS)
def test_check_env(option):
    env = gym.make(env_id("kinematic", option))
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=1)  # through gym.make's wrappers as well
    for _ in range(10):
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
    env.close()


def test_observation_stays_in_bounds(domain):
    env = domain.make_env("carry")
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(2000):
        obs, _, te, tr, _ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        if te or tr:
            env.reset()


# --- stagers and predicates -------------------------------------------------------


def _stage_batch(domain, stager, n, seed):
    sim = domain.make_simulator(seed)
    rng = np.random.default_rng(seed)
    feats, violated = [], 0
    for _ in range(n):
        sim.new_scene(rng)
        stager(sim, rng)
        feats.append(sim.features())
        violated += bool(sim.violations())
    return np.array(feats), violated


@pytest.mark.parametrize("kind", ["origin", "probe"])
@pytest.mark.parametrize("option", OPTIONS)
def test_stagers_satisfy_init(domain, option, kind):
    stager = getattr(domain, f"{kind}_stager")(option)
    feats, violated = _stage_batch(domain, stager, 1000, seed=3)
    spec = domain.spec(option)
    init = spec.holds("init", LAYOUT.view(feats))
    assert init.shape == (1000,) and init.all()
    assert violated == 0
    # one-vector and batch predicates agree
    single = [bool(spec.holds("init", LAYOUT.view(f))) for f in feats[:50]]
    assert single == init[:50].tolist()


def _all_staged(domain, n=300, seed=0):
    parts = []
    for i, option in enumerate(OPTIONS):
        for kind in ("origin", "probe"):
            parts.append(_stage_batch(domain, getattr(domain, f"{kind}_stager")(option), n, seed + i)[0])
    return np.concatenate(parts)


def _perturb(feats, rng):
    out = feats.copy()
    noisy = [LAYOUT.slice(n) for n in ("ee_pos", "cup_pos", "target_pos")]
    for s in noisy:
        out[:, s] += rng.normal(0, rng.choice([0.002, 0.01, 0.05], size=(len(out), 1)), size=out[:, s].shape)
    for name in ("grasped", "tipped"):
        col = LAYOUT.slice(name).start
        flip = rng.random(len(out)) < 0.2
        out[flip, col] = 1.0 - out[flip, col]
    for name, scale in (("gripper", 1.0), ("cup_target_yaw", math.pi / 2), ("ee_cup_yaw", math.pi / 2)):
        col = LAYOUT.slice(name).start
        redo = rng.random(len(out)) < 0.2
        out[redo, col] = rng.uniform(0, scale, redo.sum())
    return out


def test_predicates_single_equals_batch(domain):
    rng = np.random.default_rng(5)
    feats = _perturb(_all_staged(domain, n=40), rng)
    view = LAYOUT.view(feats)
    for option in OPTIONS:
        spec = domain.spec(option)
        for cond in ("init", "term", "maintain"):
            batch = spec.holds(cond, view)
            single = np.array([bool(spec.holds(cond, LAYOUT.view(f))) for f in feats])
            np.testing.assert_array_equal(batch, single, err_msg=f"{option}.{cond}")
        dist = np.asarray(spec.distance(view))
        single = np.array([spec.distance(LAYOUT.view(f)) for f in feats])
        np.testing.assert_allclose(dist, single, rtol=1e-12, atol=1e-12)
        assert np.all(dist >= 0)
    # batches of any leading shape
    assert domain.spec("place").holds("term", LAYOUT.view(feats[:12].reshape(3, 4, -1))).shape == (3, 4)


@pytest.mark.parametrize("first,second", PAIRS)
def test_term_implies_next_init(domain, first, second):
    rng = np.random.default_rng(7)
    base = _all_staged(domain, n=300)
    feats = np.concatenate([base] + [_perturb(base, rng) for _ in range(3)])
    view = LAYOUT.view(feats)
    term = domain.spec(first).holds("term", view)
    init = domain.spec(second).holds("init", view)
    assert term.sum() >= 100, "too few TERM states to test the implication"
    assert init[term].all(), f"TERM({first}) does not imply INIT({second}) on {np.sum(term & ~init)} states"


def test_facts(domain):
    sim = domain.make_simulator(0)
    rng = np.random.default_rng(0)
    domain.origin_stager("grasp")(sim, rng)
    facts = domain.facts(sim.features())
    assert facts == {"near": True, "holding": False, "lifted": False, "above_target": False, "placed": False}
    domain.origin_stager("place")(sim, rng)
    facts = domain.facts(sim.features())
    assert facts["holding"] and facts["lifted"] and facts["above_target"] and not facts["placed"]
    batch = domain.facts(np.stack([sim.features()] * 3))
    assert batch["holding"].shape == (3,)


# --- each option is feasible from its own origin ------------------------------------


@pytest.mark.parametrize("option", OPTIONS)
def test_scripted_controller_succeeds_from_own_origin(domain, option):
    env = domain.make_env(option)
    rate, infos = success_rate(env, SCRIPTS[option], 100)
    assert rate == 1.0, [i["violation"] for i in infos if not i["is_success"]][:5]
    assert max(i["steps"] for i in infos) < env.horizon


# --- physics ------------------------------------------------------------------------


def _sim_at(domain, option, seed=0):
    sim = domain.make_simulator(seed)
    rng = np.random.default_rng(seed)
    domain.origin_stager(option)(sim, rng)
    return sim, rng


def test_misaligned_grasp_knocks_the_cup(domain):
    sim, _ = _sim_at(domain, "grasp")
    sim.psi = sim.psic + 0.8  # handle across the fingers
    policy = make_grasp_policy(rotate=False)
    for _ in range(5):
        sim.step(policy(sim.observation()))
    assert "cup_tipped" in sim.violations()
    assert not sim.held and sim.features()[LAYOUT.slice("tipped")][0] == 1.0


def test_aligned_grasp_holds_and_cup_follows_gripper(domain):
    sim, _ = _sim_at(domain, "grasp")
    for _ in range(3):
        sim.step(np.array([0, 0, 0, 0, -1.0]))
    assert sim.held and not sim.violations()
    offset = sim.features()[LAYOUT.slice("ee_pos")] - sim.features()[LAYOUT.slice("cup_pos")]
    for _ in range(10):
        sim.step(np.array([1.0, -0.5, 0.5, 0, -1.0]))
    f = sim.features()
    np.testing.assert_allclose(f[LAYOUT.slice("ee_pos")] - f[LAYOUT.slice("cup_pos")], offset, atol=1e-12)
    assert f[LAYOUT.slice("cup_pos")][2] > 0.09
    yaw0, rel0 = sim.psic, sim.features()[LAYOUT.slice("ee_cup_yaw")]
    for _ in range(3):
        sim.step(np.array([0, 0, 0, 1.0, -1.0]))  # rotating the gripper rotates the cup
    assert abs(wrap_half_pi(sim.psic - yaw0 - 0.6)) < 1e-9
    np.testing.assert_allclose(sim.features()[LAYOUT.slice("ee_cup_yaw")], rel0, atol=1e-12)
    assert LAYOUT.view(f)["grasped"] == 1.0


def test_release_high_tips_the_cup(domain):
    sim, _ = _sim_at(domain, "carry")
    assert sim.cz >= 0.12
    for _ in range(2):
        sim.step(np.array([0, 0, 0, 0, 1.0]))
    assert not sim.held and sim.cz == 0.0
    assert sim.violations() == ("cup_tipped",)
    q = sim.features()[LAYOUT.slice("cup_quat")]
    up = _rotate_z_axis(q)
    assert abs(up[2]) < 1e-9  # the cup's axis is horizontal


def _rotate_z_axis(q):
    w, x, y, z = q
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def test_release_low_lands_upright(domain):
    sim, _ = _sim_at(domain, "lift")
    for _ in range(2):
        sim.step(np.array([0, 0, 0, 0, 1.0]))
    assert not sim.held and sim.cz == 0.0 and not sim.violations()


def test_closed_gripper_pushing_the_cup_collides(domain):
    sim, _ = _sim_at(domain, "reach")
    sim.set_gripper(sim.cx + 0.1, sim.cy, 0.05, 0.0, 0.0)  # closed, beside the cup, below its rim
    for _ in range(10):
        sim.step(np.array([-1.0, 0, 0, 0, -1.0]))
        if sim.violations():
            break
    assert set(sim.violations()) == {"collision", "cup_tipped"}


def test_gripper_hitting_the_table_collides(domain):
    sim, _ = _sim_at(domain, "reach")
    sim.set_gripper(0.3, 0.3, 0.05, 0.0, 1.0)
    for _ in range(5):
        sim.step(np.array([0, 0, -1.0, 0, 1.0]))
    assert sim.violations() == ("collision",)


def test_cup_off_table(domain):
    sim, _ = _sim_at(domain, "carry")
    sim.set_held(0.39, 0.0, 0.2, 0.0, 0.0, 0.0, 0.04, 0.0)
    assert not sim.violations()
    sim.step(np.array([1.0, 0, 0, 0, -1.0]))
    assert sim.violations() == ("cup_off_table",)


# --- state save/restore ---------------------------------------------------------------


def test_save_restore_is_exact(domain):
    sim, rng = _sim_at(domain, "grasp", seed=4)
    actions = rng.uniform(-1, 1, (80, 5))
    for a in actions[:10]:
        sim.step(a)
    saved = sim.get_state()

    def rollout():
        out = []
        for a in actions[10:]:
            sim.step(a)
            out.append(np.concatenate([sim.observation(), sim.features(), sim.get_state()]))
        return np.array(out)

    first = rollout()
    other = domain.make_simulator(99)
    other.set_state(saved)
    np.testing.assert_array_equal(other.get_state(), saved)
    sim.set_state(saved)
    np.testing.assert_array_equal(rollout(), first)


def test_foreign_state_raises(domain):
    sim = domain.make_simulator(0)
    state = sim.get_state()
    for bad in (state[1:], np.zeros(len(state)), np.ones(7), np.concatenate([state, [0.0]])):
        with pytest.raises(ValueError, match="kinematic-domain state"):
            sim.set_state(bad)
    wrong_version = state.copy()
    wrong_version[1] = 2.0
    with pytest.raises(ValueError, match="version"):
        sim.set_state(wrong_version)


def test_state_pool_restarts_exactly(domain):
    env = domain.make_env("lift")
    env.reset(seed=0)
    state = env.sim.get_state()
    obs, _ = env.reset(options={"start": StatePool(state[None])})
    np.testing.assert_array_equal(env.sim.get_state(), state)


# --- the point of the domain: connected but not composable ---------------------------


def _result_states(domain, option, policy, n, seed=0):
    env = domain.make_env(option)
    infos = [run_episode(env, policy, seed=seed + i) for i in range(n)]
    assert all(i["is_success"] for i in infos)
    return np.array([i["end_state"] for i in infos])


def test_reach_grasp_connected_not_composable(domain):
    results = _result_states(domain, "reach", reach_policy, 100)
    env = domain.make_env("grasp", start=StatePool(results))
    naive, infos = success_rate(env, make_grasp_policy(rotate=False), 100)
    assert naive < 0.4, naive  # trained only pre-aligned: mostly knocks the cup
    assert any(i["violation"] == "cup_tipped" for i in infos)
    adapted, _ = success_rate(env, make_grasp_policy(rotate=True), 100)
    assert adapted == 1.0


def test_carry_place_connected_not_composable(domain):
    results = _result_states(domain, "carry", carry_policy, 100)
    env = domain.make_env("place", start=StatePool(results))
    naive, _ = success_rate(env, make_place_policy(rotate=False), 100)
    assert naive < 0.4, naive
    adapted, _ = success_rate(env, make_place_policy(rotate=True), 100)
    assert adapted == 1.0


def test_grasp_lift_composable(domain):
    results = _result_states(domain, "grasp", make_grasp_policy(rotate=False), 100)
    env = domain.make_env("lift", start=StatePool(results))
    rate, _ = success_rate(env, lift_policy, 100)
    assert rate == 1.0
    # grasp's results lie in lift's origin region (aligned, 0.03-0.06 above the cup bottom)
    sim = KinematicSimulator()
    for s in results:
        sim.set_state(s)
        assert sim.held and abs(sim.dpsi - round(sim.dpsi / math.pi) * math.pi) <= 0.12
        assert 0.03 <= sim.oz <= 0.06


def test_a_task_that_asks_more_than_term_ends_where_a_plan_would(domain):
    """A result method's task (TERM and more) is trained to reach TERM only where it wants: TERM without it ends the
    episode as a failure, as a plan would stop the option there."""
    from retread.domains.base import TERM_TOO_SOON, OptionTask
    from retread.skills.samples import SampleSet

    class Never(OptionTask):
        asks_more_than_term = True

        def success(self, features):
            return False

    zoo = get_domain("kinematic").zoo_dir / "reach" / "result.npz"
    if not zoo.exists():
        pytest.skip("kinematic zoo not trained")
    ends = SampleSet.load(zoo, kind="result")
    at_term = StatePool(ends.states[ends.extras["success"]][:1])
    for task, success, violation in ((None, True, None), (Never(domain.spec("reach")), False, TERM_TOO_SOON)):
        env = domain.make_env("reach", start=at_term, task=task)
        env.reset(seed=0)
        _, _, terminated, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert terminated and info["is_success"] is success and info["violation"] == violation
        env.close()


def test_a_training_constraint_ends_training_episodes_only(domain, monkeypatch):
    """An option's training constraint ends the episodes it is trained and judged on (CARELESS), never those a plan
    or a recorded set runs."""
    import dataclasses

    from retread.domains.base import CARELESS

    spec = dataclasses.replace(domain.spec("reach"), training_constraint=lambda f: np.zeros(len(f), dtype=bool))
    monkeypatch.setattr(domain, "spec", lambda option: spec)
    for training, violation in ((False, None), (True, CARELESS)):
        env = domain.make_env("reach", training=training)
        env.reset(seed=0)
        _, _, terminated, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert info["violation"] == violation and terminated is training and not info["is_success"]
        env.close()
