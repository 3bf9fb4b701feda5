"""Kinova3 door domain: scene, predicates, stagers, state, planner facts, Gymnasium envs.

One simulator per module (building one takes ~1 s); every test stages what it needs. Predicates are also
checked on constructed feature vectors, without a simulator.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from retread.domains import env_id, get_domain
from retread.domains.base import Continue
from retread.domains.kinova3 import door_options as do
from retread.domains.kinova3.constants import (
    DOOR_X,
    DOOR_Y,
    DOOR_YAW,
    EE_DOWN_QUAT,
    HINGE_CLEAR,
    HINGE_OPEN,
    LATCH_TURNED,
    LATCH_UNLOCKED,
    NEAR_ALONG,
    TABLE_OFFSET,
)
from retread.domains.kinova3.door_options import LAYOUT
from retread.planning import htn
from retread.skills.option import TERM_BONUS

pytestmark = pytest.mark.robosuite

OPTIONS = ("reach", "grasp", "turn", "pull")
ROOT = Path(__file__).resolve().parent.parent


def _load_scripted():
    spec = importlib.util.spec_from_file_location("door_scripted", ROOT / "scripts" / "door_scripted.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


scripted = _load_scripted()


DOMAIN = get_domain("kinova3-door")


@pytest.fixture(scope="module")
def sim():
    sim = DOMAIN.make_simulator(seed=0)
    yield sim
    sim.close()


def view(features):
    return LAYOUT.view(np.asarray(features, dtype=np.float64))


def stage(sim, option, rng, kind="origin"):
    """A fresh scene, then ``option``'s origin (or probe) stager; the staged features."""
    sim.new_scene(rng)
    {"origin": DOMAIN.origin_stager, "probe": DOMAIN.probe_stager}[kind](option)(sim, rng)
    return sim.features()


# --- constructed states (no simulator) ---------------------------------------------------


def _mat2quat(mat):
    import mujoco

    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.asarray(mat, dtype=np.float64).reshape(9))
    return -quat if quat @ EE_DOWN_QUAT < 0 else quat  # the simulator's hemisphere


def constructed(*, latch=0.0, hinge=0.0, offset=(0.0, 0.0, 0.0), front=True, gripper=1.0, grasped=0.0, yaw=1.4):
    """A door state: the hand at ``offset`` (along, across, out) from the grasp point, in a front grasp or top-down."""
    f = LAYOUT.pack(ee_pos=np.zeros(3), ee_quat=EE_DOWN_QUAT, gripper=gripper, handle_pos=[-0.13, -0.25, 1.07],
                    door_yaw=yaw, hinge=hinge, latch=latch, grasped=grasped, table_z=TABLE_OFFSET[2])
    v = LAYOUT.view(f)
    u, across, n = do.lever_axes(v)
    v["ee_pos"][:] = v["handle_pos"] + np.column_stack([u, across, n]) @ np.asarray(offset, dtype=np.float64)
    if front:
        v["ee_quat"][:] = _mat2quat(do.front_grasp_orientation(across, n))
    return f


def test_feature_layout_and_registration():
    assert LAYOUT.fields == (
        ("ee_pos", 3), ("ee_quat", 4), ("gripper", 1), ("handle_pos", 3), ("door_yaw", 1), ("hinge", 1),
        ("latch", 1), ("grasped", 1), ("table_z", 1),
    )  # fmt: skip
    assert DOMAIN.layout is LAYOUT and DOMAIN.option_names == OPTIONS
    assert {env_id("kinova3-door", o) for o in OPTIONS} == {f"retread/Kinova3Door-{o.title()}-v0" for o in OPTIONS}
    assert all(env_id("kinova3-door", o) in gym.registry for o in OPTIONS)
    # the planner's open_door task calls exactly these options, with these objects
    assert htn.TASKS["open_door"].options == OPTIONS
    assert [DOMAIN.spec(o).params for o in OPTIONS] == [("handle",), ("handle",), ("handle",), ("door",)]


def test_lever_frame_turns_down_with_the_latch():
    level, down = view(constructed()), view(constructed(latch=np.pi / 2))
    u0, v0, n0 = do.lever_axes(level)
    u1, v1, n1 = do.lever_axes(down)
    np.testing.assert_allclose(v0, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(u1, [0, 0, -1], atol=1e-12)  # turned a quarter down: the lever points down
    np.testing.assert_allclose(v1, u0, atol=1e-12)
    np.testing.assert_allclose(n0, n1)
    assert abs(u0 @ n0) < 1e-12 and abs(v0 @ n0) < 1e-12


def test_near_needs_a_front_grasp_at_the_grasp_point():
    assert do.near(view(constructed()))
    assert do.near(view(constructed(offset=(0.9 * NEAR_ALONG, 0.0, 0.0))))
    assert do.near(view(constructed(latch=0.2)))  # the lever's frame, not the world's
    assert not do.near(view(constructed(offset=(1.2 * NEAR_ALONG, 0.0, 0.0))))
    assert not do.near(view(constructed(offset=(0.0, 0.0, 0.03))))  # still out in front of the lever
    assert not do.near(view(constructed(front=False)))  # top-down, as over a cup
    assert not do.near(view(constructed(gripper=0.5)))
    assert not do.near(view(constructed(grasped=1.0)))
    assert not do.near(view(constructed(hinge=HINGE_OPEN + 0.01)))


def test_turned_relocked_and_open_thresholds():
    held = dict(gripper=0.3, grasped=1.0)
    assert not do.turned(view(constructed(latch=LATCH_TURNED - 0.01, **held)))
    assert do.turned(view(constructed(latch=LATCH_TURNED, **held)))
    assert not do.turned(view(constructed(latch=LATCH_TURNED, gripper=0.3)))  # let go: the spring turns it back
    assert do.relocked(view(constructed(latch=LATCH_UNLOCKED - 0.01, hinge=HINGE_CLEAR - 0.01)))
    assert not do.relocked(view(constructed(latch=LATCH_UNLOCKED, hinge=0.0)))
    assert not do.relocked(view(constructed(latch=0.0, hinge=HINGE_CLEAR)))  # the latch tip is past the frame
    assert not do.door_open(view(constructed(hinge=HINGE_OPEN)))  # robosuite: hinge_qpos > 0.3
    assert do.door_open(view(constructed(hinge=HINGE_OPEN + 1e-6)))
    pull = DOMAIN.spec("pull")
    assert not pull.holds("maintain", view(constructed(latch=1.2, **held)))  # relocked
    assert not pull.holds("maintain", view(constructed(latch=1.4, gripper=0.3)))  # the handle lost
    assert pull.holds("maintain", view(constructed(latch=0.0, hinge=0.25, **held)))


def test_shaping_is_zero_at_term_and_grows_away_from_it():
    f = view(np.array([constructed(), constructed(offset=(0.0, 0.0, 0.05)), constructed(offset=(0.05, 0.0, 0.0)),
                       constructed(front=False)]))
    d = DOMAIN.spec("reach").distance(f)
    assert d[0] == pytest.approx(0.0, abs=1e-9)
    assert d[2] > d[1] > 0  # the cone: straight out in front is closer than beside at the same distance
    assert d[3] > 0
    turn, pull = DOMAIN.spec("turn"), DOMAIN.spec("pull")
    assert turn.distance(view(constructed(latch=LATCH_TURNED))) == 0.0 < turn.distance(view(constructed(latch=1.0)))
    assert pull.distance(view(constructed(hinge=HINGE_OPEN))) == 0.0 < pull.distance(view(constructed(hinge=0.1)))


@pytest.mark.parametrize(("facts", "plan"), [
    ({}, ["reach(handle)", "grasp(handle)", "turn(handle)", "pull(door)"]),
    ({"near_handle": True}, ["grasp(handle)", "turn(handle)", "pull(door)"]),
    ({"near_handle": True, "holding_handle": True}, ["turn(handle)", "pull(door)"]),
    ({"near_handle": True, "holding_handle": True, "handle_turned": True}, ["pull(door)"]),
    ({"door_open": True}, []),
])  # fmt: skip
def test_the_planner_plans_from_door_facts(facts, plan):
    start = {fact: False for fact in htn.task_facts("open_door")}
    assert [str(s) for s in htn.plan("open_door", {**start, **facts})] == plan


def test_the_door_task_runs_in_the_door_scene_unless_told_otherwise():
    assert htn.task_domain("open_door") == "kinova3-door"
    assert htn.task_domain("pick_place") == "kinova3"
    assert htn.task_domain("open_door", "kinematic") == "kinematic"


# --- scene ------------------------------------------------------------------------------------


def test_scenes_place_the_door_over_the_placement_ranges(sim):
    rng = np.random.default_rng(1)
    poses = []
    for _ in range(40):
        sim.new_scene(rng)
        f = view(sim.features())
        pos = sim.m.body_pos[sim.door_root] - np.asarray(TABLE_OFFSET)
        assert DOOR_X[0] <= pos[0] <= DOOR_X[1] and DOOR_Y[0] <= pos[1] <= DOOR_Y[1]
        assert DOOR_YAW[0] + np.pi - 1e-3 <= f["door_yaw"] <= DOOR_YAW[1] + np.pi + 1e-3  # the normal faces the arm
        assert f["hinge"] == 0.0 and f["latch"] == 0.0 and f["grasped"] == 0.0 and sim.violations() == ()
        poses.append([*pos[:2], f["door_yaw"]])
    spread = np.ptp(np.array(poses), axis=0)
    assert spread[0] > 0.05 and spread[1] > 0.03 and spread[2] > 0.2  # far wider than robosuite's 2 cm / 0.25 rad


def test_observation_is_the_cup_scenes_layout_with_the_lever_as_the_cup(sim):
    from retread.domains.kinova3.simulator import REL_SCALE

    f = view(stage(sim, "pull", np.random.default_rng(2)))
    obs = sim.observation()
    pivot = sim.d.xpos[sim.latch_body]
    np.testing.assert_allclose(obs[-9:-6], REL_SCALE * (f["ee_pos"] - f["handle_pos"]), atol=1e-5)
    np.testing.assert_allclose(obs[-6:-3], REL_SCALE * (f["handle_pos"] - pivot), atol=1e-5)
    np.testing.assert_allclose(obs[-3:], sim.d.xmat[sim.latch_body].reshape(3, 3)[:, 2], atol=1e-6)  # the cup's up-axis slot
    assert obs[-10] == pytest.approx(f["hinge"], abs=1e-6)  # the cup context's slot
    assert (sim.observation_space, sim.action_space) == get_domain("kinova3").spaces()
    # the named parts (OBSERVATION) tile the observation in order
    from retread.domains.kinova3.constants import OBSERVATION

    parts = list(OBSERVATION.values())
    assert parts[0].start == 0 and parts[-1].stop == obs.shape[0]
    assert all(a.stop == b.start for a, b in zip(parts, parts[1:]))
    np.testing.assert_allclose(obs[OBSERVATION["ee_pos"]], f["ee_pos"], atol=1e-6)
    np.testing.assert_allclose(obs[OBSERVATION["object"]], f["handle_pos"], atol=1e-6)
    np.testing.assert_allclose(obs[OBSERVATION["target"]], pivot, atol=1e-6)


def test_the_cup_scenes_policies_load_and_run_here(sim):
    from retread.adaptation.library import Library
    from retread.skills.option import SB3Policy

    cup = Library.of("kinova3")
    if not cup.has("reach"):
        pytest.skip("needs the shipped reach: retread train reach --domain kinova3")
    policy = SB3Policy(cup.entry("reach").model(observation_space=sim.observation_space, action_space=sim.action_space))
    env = DOMAIN.make_env("reach", sim=sim)
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        assert np.isfinite(reward) and env.observation_space.contains(obs)
        if terminated or truncated:
            break


# --- the cup's view of the door (residual reuse of the cup's reach) --------------------------------


@pytest.mark.parametrize("option", OPTIONS)
def test_the_lever_axes_read_from_the_observation_are_the_features(sim, option):
    from retread.domains.kinova3.cup_view import observed_lever_axes

    f = view(stage(sim, option, np.random.default_rng(30 + OPTIONS.index(option)), kind="probe"))
    for observed, exact in zip(observed_lever_axes(sim.observation()), do.lever_axes(f)):
        np.testing.assert_allclose(observed, exact[0] if exact.ndim > 1 else exact, atol=1e-5)


def _in_front_grasp(sim, tilt=0.0):
    """The observation of a hand at the grasp point in a front grasp, turned ``tilt`` rad about the lever's axis."""
    from retread.domains.kinova3.constants import OBSERVATION
    from retread.domains.kinova3.door_staging import front_grasp

    stage(sim, "reach", np.random.default_rng(40))
    point, mat = front_grasp(sim, tilt=(tilt, 0.0))
    obs = sim.observation()
    obs[OBSERVATION["ee_pos"]], obs[OBSERVATION["ee_quat"]] = point, _mat2quat(mat)
    return obs, mat


def test_the_cup_view_shows_a_front_grasp_as_a_top_down_hand_at_the_cup(sim):
    from retread.domains.kinova3.constants import OBSERVATION
    from retread.domains.kinova3.cup_view import CupView

    cup_obs = np.zeros(sim.observation_space.shape, dtype=np.float32)
    cup_obs[OBSERVATION["object"]] = (0.05, -0.1, 0.85)
    cup_obs[OBSERVATION["joint_cos"]] = 1.0
    obs, grasp = _in_front_grasp(sim)
    seen, to_door = CupView(cup_obs, max_turn_deg=20.0)(obs)
    np.testing.assert_allclose(seen[OBSERVATION["ee_pos"]], cup_obs[OBSERVATION["object"]], atol=1e-5)
    np.testing.assert_allclose(seen[OBSERVATION["ee_to_object"]], 0.0, atol=1e-4)
    np.testing.assert_allclose(seen[OBSERVATION["ee_quat"]], EE_DOWN_QUAT, atol=1e-5)
    np.testing.assert_array_equal(seen[OBSERVATION["joint_cos"]], 1.0)  # the arm shown in the cup's posture
    np.testing.assert_array_equal(seen[OBSERVATION["finger_pos"]], obs[OBSERVATION["finger_pos"]])  # the hand's own
    # the cup's reach goes down onto a cup: through the view, into the door along the approach axis
    action = to_door(np.array([0.0, 0.0, -0.5, 0.0, 0.0, 0.0, -1.0]))
    np.testing.assert_allclose(action[:3], 0.5 * grasp[:, 2], atol=1e-6)
    assert action[6] == -1.0


def test_the_cup_view_shows_at_most_its_turn(sim):
    from retread.domains.kinova3.constants import OBSERVATION
    from retread.domains.kinova3.cup_view import CupView

    cup_obs = np.zeros(sim.observation_space.shape, dtype=np.float32)
    for tilt_deg, shown_deg in ((10.0, 10.0), (60.0, 20.0)):
        obs, _ = _in_front_grasp(sim, tilt=np.radians(tilt_deg))
        seen, _ = CupView(cup_obs, max_turn_deg=20.0)(obs)
        shown = 2 * np.degrees(np.arccos(min(1.0, abs(float(seen[OBSERVATION["ee_quat"]] @ EE_DOWN_QUAT)))))
        assert shown == pytest.approx(shown_deg, abs=0.1)
        np.testing.assert_allclose(seen[OBSERVATION["ee_pos"]], 0.0, atol=1e-5)  # the hand is at the grasp point


def test_a_residual_entry_runs_the_cups_reach_through_the_view(sim):
    from retread.adaptation.library import Library
    from retread.domains.training import deployed_policy
    from retread.skills.residual import ResidualPolicy
    from retread.skills.zoo import ZooEntry

    cup = Library.of("kinova3")
    if not cup.has("reach"):
        pytest.skip("needs the shipped reach: retread train reach --domain kinova3")

    class Still:  # a residual that corrects nothing: the policy is the cup's reach seen through the view
        model = None

        def __call__(self, observation):
            return np.zeros(7)

    cup_obs = np.zeros(sim.observation_space.shape, dtype=np.float32)
    manifest = {"residual": {"cup_observation": cup_obs.tolist(), "max_turn_deg": 20.0, "scale": [1.0] * 7},
                "reused_from": {"domain": "kinova3", "option": "reach",
                                "model.zip": cup.entry("reach").manifest["files"]["model.zip"]}}
    spaces = (sim.observation_space, sim.action_space)
    policy = deployed_policy(DOMAIN, ZooEntry(DOMAIN.zoo_dir / "reach", manifest), Still(), spaces)
    assert isinstance(policy, ResidualPolicy)
    env = DOMAIN.make_env("reach", sim=sim)
    obs, _ = env.reset(seed=5)
    seen, to_door = policy.action.view(obs)
    np.testing.assert_allclose(policy(obs), to_door(policy.action.base(seen)))
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        assert np.isfinite(reward) and env.observation_space.contains(obs)


# --- stagers -----------------------------------------------------------------------------------


@pytest.mark.parametrize("option", OPTIONS)
def test_stagers_yield_clean_init_states(sim, option):
    rng = np.random.default_rng(10 + OPTIONS.index(option))
    spec = DOMAIN.spec(option)
    for kind, n in (("origin", 15), ("probe", 10)):
        for _ in range(n):
            f = stage(sim, option, rng, kind)
            assert spec.holds("init", view(f)) and sim.violations() == (), (option, kind, sim.violations())


def test_probe_is_broader_than_origin(sim):
    rng = np.random.default_rng(11)

    def spread(option, kind, field):
        return np.array([view(stage(sim, option, rng, kind))[field] for _ in range(8)]).std(axis=0).sum()

    assert spread("grasp", "probe", "ee_pos") - spread("grasp", "probe", "handle_pos") > \
        spread("grasp", "origin", "ee_pos") - spread("grasp", "origin", "handle_pos")
    for option in ("turn", "pull"):
        probe, origin = (view([stage(sim, option, rng, kind) for _ in range(8)]) for kind in ("probe", "origin"))
        for field in ("latch", "gripper"):  # probes grip the lever for real: the fingers from first touch to squeezed
            assert probe[field].std() > origin[field].std(), (option, field)


def test_probe_grips_are_real_grasps_of_the_lever(sim):
    """A probe's grasp closes the gripper on the lever from an open hand: it holds, and the grip it measures can be
    put back at any latch angle."""
    from retread.domains.kinova3.door_staging import grip_lever, stage_holding_lever

    rng = np.random.default_rng(13)
    grips = []
    for _ in range(6):
        sim.new_scene(rng)
        grasp = grip_lever(sim, rng)
        if grasp is not None:
            assert grasp["grasped"] and not sim.violations()
            assert stage_holding_lever(sim, 0.0, 0.8, grasp=grasp)
            grips.append(view(sim.features())["gripper"])
    assert len(grips) >= 4 and np.ptp(grips) > 0.02


def test_probes_cover_where_the_upstream_really_ends():
    """Turn's and pull's recorded starts reach grasp's and turn's real ends (else the oracle extrapolates)."""
    from retread.adaptation.library import Library

    library = Library.of(DOMAIN)
    if not all(library.has(o) for o in ("grasp", "turn", "pull")):
        pytest.skip("needs the shipped door grasp, turn and pull")
    oracle = library.oracle()
    for upstream, downstream in (("grasp", "turn"), ("turn", "pull")):
        assert oracle.pair(library.record(upstream), library.record(downstream)).covered >= 0.9, (upstream, downstream)


def test_term_implies_next_init_on_staged_batches(sim):
    rng = np.random.default_rng(12)
    rows = [stage(sim, o, rng, kind) for o in OPTIONS for kind in ("origin", "probe") for _ in range(3)]
    base = np.repeat(np.array(rows), 30, axis=0)
    jitter = base.copy()
    jitter[:, LAYOUT.slice("ee_pos")] += rng.normal(0, 0.01, (len(base), 3))
    jitter[:, LAYOUT.slice("latch")] += rng.normal(0, 0.1, (len(base), 1))
    jitter[:, LAYOUT.slice("hinge")] = np.abs(jitter[:, LAYOUT.slice("hinge")] + rng.normal(0, 0.15, (len(base), 1)))
    f = view(np.vstack([base, jitter]))
    for a, b in zip(OPTIONS, OPTIONS[1:]):
        term = DOMAIN.spec(a).holds("term", f)
        assert term.sum() >= 20, a
        np.testing.assert_array_equal(term, DOMAIN.spec(b).holds("init", f))
    for option in OPTIONS:  # vectorised: a batch gives what one row at a time gives
        spec = DOMAIN.spec(option)
        for condition in ("init", "term", "maintain"):
            whole = spec.holds(condition, f)
            assert whole.shape == (len(f.array),) and whole.dtype == bool
            np.testing.assert_array_equal(whole[::97], [bool(spec.holds(condition, view(r))) for r in f.array[::97]])
        assert np.all(np.asarray(spec.distance(f)) >= 0)


def test_facts_from_staged_states_plan_the_rest_of_the_task(sim):
    rng = np.random.default_rng(13)
    expected = {
        "reach": ["reach(handle)", "grasp(handle)", "turn(handle)", "pull(door)"],
        "grasp": ["grasp(handle)", "turn(handle)", "pull(door)"],
        "turn": ["turn(handle)", "pull(door)"],
        "pull": ["pull(door)"],
    }
    for option, plan in expected.items():
        facts = DOMAIN.facts(stage(sim, option, rng))
        assert set(facts) == set(htn.task_facts("open_door"))
        assert [str(s) for s in htn.plan("open_door", facts)] == plan, (option, facts)


# --- constraints --------------------------------------------------------------------------------


def test_pushing_into_the_panel_is_a_collision(sim):
    from retread.domains.kinova3.door_staging import front_grasp, stage_open_hand

    env = DOMAIN.make_env("reach", sim=sim)
    env.reset(seed=4)
    assert stage_open_hand(sim, *front_grasp(sim, offset=(0.0, -0.12, 0.05)))  # 12 cm below the lever
    _, _, n = do.lever_axes(view(sim.features()))
    for _ in range(15):
        _, _, terminated, _, info = env.step(np.r_[-n, 0.0, 0.0, 0.0, -1.0].astype(np.float32))
        if terminated:
            break
    assert terminated and info["violation"] == "collision"
    assert any("Door_panel" in a + b for a, b, _ in sim.contacts())


def test_fingers_on_the_lever_are_not_a_collision(sim):
    rng = np.random.default_rng(14)
    for option in ("turn", "pull"):
        stage(sim, option, rng)
        assert view(sim.features())["grasped"] == 1.0 and "collision" not in sim.violations()
        assert any("Door_handle" in a + b for a, b, _ in sim.contacts())


# --- state ----------------------------------------------------------------------------------------


def test_state_round_trip_carries_the_door_pose(sim):
    rng = np.random.default_rng(15)
    stage(sim, "pull", rng)
    for a in rng.uniform(-1, 1, (3, 7)):
        sim.step(a)
    state, features = sim.get_state(), sim.features()
    pose = sim.m.body_pos[sim.door_root].copy(), sim.m.body_quat[sim.door_root].copy()
    actions = rng.uniform(-1, 1, (20, 7))
    first = []
    for a in actions:
        sim.step(a)
        first.append(np.r_[sim.features(), sim.observation()])
    sim.new_scene(rng)  # another door pose
    assert not np.allclose(sim.m.body_pos[sim.door_root], pose[0])
    sim.set_state(state)
    np.testing.assert_array_equal(sim.m.body_pos[sim.door_root], pose[0])
    np.testing.assert_array_equal(sim.m.body_quat[sim.door_root], pose[1])
    np.testing.assert_array_equal(sim.features(), features)
    again = []
    for a in actions:
        sim.step(a)
        again.append(np.r_[sim.features(), sim.observation()])
    np.testing.assert_array_equal(np.array(again), np.array(first))

    other = DOMAIN.make_simulator(seed=99)
    try:
        other.set_state(state)
        np.testing.assert_array_equal(other.features(), features)
    finally:
        other.close()


def test_cup_and_door_states_do_not_mix(sim):
    cup = get_domain("kinova3").make_simulator(seed=0)
    try:
        with pytest.raises(ValueError, match="different MuJoCo model"):
            sim.set_state(cup.get_state())
        with pytest.raises(ValueError, match="different MuJoCo model"):
            cup.set_state(sim.get_state())
    finally:
        cup.close()


# --- episodes ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("option", ("turn", "pull"))
def test_scripted_control_reaches_term_from_the_origin(sim, option):
    env = DOMAIN.make_env(option, sim=sim)
    for seed in (20, 21):
        outcome = scripted.run_episode(env, seed)
        assert outcome["success"], outcome


def test_scripted_chain_opens_the_door(sim):
    """reach -> grasp -> turn -> pull from reach's origin, scripted: every TERM is the next option's INIT."""
    envs = {o: DOMAIN.make_env(o, sim=sim) for o in OPTIONS}
    for position, option in enumerate(OPTIONS):
        outcome = scripted.run_episode(envs[option], 22 if position == 0 else None)
        assert outcome["success"], (option, outcome)
    assert htn.goal_reached("open_door", DOMAIN.facts(sim.features()))


@pytest.mark.parametrize("option", OPTIONS)
def test_random_policy_smoke(sim, option):
    env = DOMAIN.make_env(option, sim=sim)
    obs, info = env.reset(seed=7)
    assert env.observation_space.contains(obs) and info["init_holds"]
    rng = np.random.default_rng(7)
    for _ in range(30):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs) and np.isfinite(reward)
        if info["violation"] is None:
            slack = env.option_spec.progress_weight * 0.15
            assert -1.0 - slack <= reward <= TERM_BONUS + slack
        assert info["violation"] in (None, "maintenance", "collision")
        if terminated or truncated:
            assert {"start_state", "end_state", "start_features", "steps"} <= set(info)
            env.reset(seed=int(rng.integers(1 << 30)))


def test_continue_keeps_the_scene(sim):
    env = DOMAIN.make_env("turn", sim=sim)
    env.reset(seed=8)
    before = sim.get_state()
    _, info = env.reset(options={"start": Continue()})
    np.testing.assert_array_equal(sim.get_state(), before)
    assert info["init_holds"]


@pytest.mark.parametrize("option", OPTIONS)
def test_gymnasium_env_checker(option):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id("kinova3-door", option))
    try:
        assert env.unwrapped.option_spec.name == option
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()
