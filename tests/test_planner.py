"""HTN planning layer (retread.planning.htn) on top of GTPyhop."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # no packaging/conftest yet: make `retread` importable
    sys.path.insert(0, str(ROOT))

from retread.errors import RetreadError  # noqa: E402
from retread.planning import htn  # noqa: E402  (imports gtpyhop silently)
from retread.planning.htn import PlanStep, plan, simulate_plan  # noqa: E402

import gtpyhop.main as gtp  # noqa: E402

PP_START = {"near": False, "holding": False, "lifted": False, "above_target": False, "placed": False}
DOOR_START = {"near_handle": False, "holding_handle": False, "handle_turned": False, "door_open": False}

PP_FULL = ["reach(cup)", "grasp(cup)", "lift(cup)", "carry(cup, target)", "place(cup, target)"]
DOOR_FULL = ["reach(handle)", "grasp(handle)", "turn(handle)", "pull(door)"]


def names(steps):
    return [str(s) for s in steps]


def test_plan_step():
    step = PlanStep("carry", ("cup", "target"))
    assert str(step) == "carry(cup, target)"
    assert step == PlanStep("carry", ("cup", "target")) and hash(step) == hash(PlanStep("carry", ("cup", "target")))
    with pytest.raises(Exception):
        step.option = "x"  # frozen


def test_registry():
    assert htn.task_names() == ["open_door", "pick_place"]
    assert set(htn.TASKS) == {"pick_place", "open_door"}
    assert htn.task_facts("pick_place") == ("near", "holding", "lifted", "above_target", "placed")
    assert htn.task_facts("open_door") == ("near_handle", "holding_handle", "handle_turned", "door_open")
    assert htn.TASKS["pick_place"].domain.__name__ == "retread_pick_place"
    assert htn.TASKS["open_door"].domain.__name__ == "retread_open_door"


@pytest.mark.parametrize(
    "task, start, full",
    [("pick_place", PP_START, PP_FULL), ("open_door", DOOR_START, DOOR_FULL)],
)
def test_plan_from_start_and_every_intermediate_state(task, start, full):
    steps = plan(task, start)
    assert names(steps) == full
    states = simulate_plan(task, start, steps)
    assert len(states) == len(steps)
    for i, state in enumerate(states):
        assert names(plan(task, state)) == full[i + 1:]
    assert plan(task, states[-1]) == []
    assert htn.goal_reached(task, states[-1]) and not htn.goal_reached(task, start)


def test_pick_place_skips_achieved_steps():
    s = PP_START
    assert names(plan("pick_place", {**s, "placed": True})) == []
    held = {**s, "near": True, "holding": True}
    assert names(plan("pick_place", {**held, "lifted": True, "above_target": True})) == ["place(cup, target)"]
    assert names(plan("pick_place", {**held, "lifted": True})) == ["carry(cup, target)", "place(cup, target)"]
    assert names(plan("pick_place", held)) == ["lift(cup)", "carry(cup, target)", "place(cup, target)"]
    assert names(plan("pick_place", {**s, "near": True})) == PP_FULL[1:]


def test_held_low_above_target_needs_lift_and_backtracking(monkeypatch):
    # Holding the cup over the target but not lifted: the "just place it"
    # shortcut method fails (place needs lifted); backtracking finds lift, place.
    facts = {**PP_START, "near": True, "holding": True, "above_target": True}
    assert names(plan("pick_place", facts)) == ["lift(cup)", "place(cup, target)"]
    # Without backtracking (GTPyhop's default greedy strategy) there is no plan,
    # and the error says which facts would make one possible.
    monkeypatch.setattr(htn, "_STRATEGY", "iterative_greedy")
    with pytest.raises(RetreadError, match=r"no plan for pick_place.*lifted=True or above_target=False"):
        plan("pick_place", facts)


def test_door_reuses_reach_and_grasp_with_handle():
    steps = plan("open_door", DOOR_START)
    assert steps[:2] == [PlanStep("reach", ("handle",)), PlanStep("grasp", ("handle",))]
    assert htn.TASKS["open_door"].domain._action_dict["reach"] is htn.TASKS["pick_place"].domain._action_dict["reach"]
    assert names(plan("open_door", {**DOOR_START, "door_open": True})) == []
    assert names(plan("open_door", {**DOOR_START, "near_handle": True})) == DOOR_FULL[1:]
    assert names(plan("open_door", DOOR_START, ("front_door",)))[-1] == "pull(front_door)"


def test_custom_args():
    assert names(plan("pick_place", PP_START, ("mug", "shelf"))) == [
        "reach(mug)", "grasp(mug)", "lift(mug)", "carry(mug, shelf)", "place(mug, shelf)"]
    with pytest.raises(RetreadError, match="takes 2"):
        plan("pick_place", PP_START, ("cup",))


def test_unknown_task_suggests():
    with pytest.raises(RetreadError, match=r"unknown task 'pick_plce'; did you mean 'pick_place'"):
        plan("pick_plce", PP_START)
    for fn in (htn.task_facts, htn.option_effects):
        with pytest.raises(RetreadError, match="open_door"):
            fn("open_dor")


def test_missing_and_bad_facts():
    with pytest.raises(RetreadError, match=r"missing 'lifted', 'placed'"):
        plan("pick_place", {"near": False, "holding": False, "above_target": False})
    with pytest.raises(RetreadError, match=r"missing 'lifted'.*unexpected 'lifed'"):
        plan("pick_place", {**{k: v for k, v in PP_START.items() if k != "lifted"}, "lifed": False})
    with pytest.raises(RetreadError, match="must be a bool"):
        plan("pick_place", {**PP_START, "near": "yes"})
    # numpy bools (what an abstraction over arrays produces) and extra facts are fine
    facts = {k: np.bool_(v) for k, v in PP_START.items()}
    assert names(plan("pick_place", {**facts, "cup_tipped": False})) == PP_FULL


def test_inconsistent_state_is_an_error():
    # lifted without holding: only lift makes the cup lifted (needs holding), and
    # place clears both, so no option sequence produces it.
    facts = {**PP_START, "near": True, "lifted": True, "above_target": True}
    with pytest.raises(RetreadError, match=r"lifted=True but holding=False"):
        plan("pick_place", facts)
    with pytest.raises(RetreadError, match=r"holding_handle=True but near_handle=False"):
        plan("open_door", {**DOOR_START, "holding_handle": True})


@pytest.mark.parametrize("task", ["pick_place", "open_door"])
def test_every_symbolic_state(task):
    spec = htn.TASKS[task]
    effects = htn.option_effects(task)
    pre = htn.option_preconditions(task)
    for facts in htn._all_states(task):
        consistent = not htn._inconsistencies(spec, facts)
        # the consistency rules are invariant under every applicable option
        for option in spec.options:
            if consistent and all(facts[f] == v for f, v in pre[option].items()):
                assert not htn._inconsistencies(spec, {**facts, **effects[option]}), (facts, option)
        if not consistent:
            with pytest.raises(RetreadError, match="inconsistent"):
                plan(task, facts)
            continue
        steps = plan(task, facts)
        assert (steps == []) == htn.goal_reached(task, facts)
        if steps:
            assert htn.goal_reached(task, simulate_plan(task, facts, steps)[-1])


def test_option_effects_and_simulation():
    assert htn.option_effects("pick_place") == {
        "reach": {"near": True},
        "grasp": {"holding": True},
        "lift": {"lifted": True},
        "carry": {"above_target": True},
        "place": {"placed": True, "holding": False, "lifted": False},
    }
    assert htn.option_effects("open_door") == {
        "reach": {"near_handle": True},
        "grasp": {"holding_handle": True},
        "turn": {"handle_turned": True},
        "pull": {"door_open": True},
    }
    assert htn.option_preconditions("pick_place")["place"] == {"holding": True, "lifted": True, "above_target": True}
    states = simulate_plan("pick_place", PP_START, plan("pick_place", PP_START))
    assert states[1] == {"near": True, "holding": True, "lifted": False, "above_target": False, "placed": False}
    assert states[-1] == {"near": True, "holding": False, "lifted": False, "above_target": True, "placed": True}
    with pytest.raises(RetreadError, match=r"grasp\(cup\) is not applicable.*near=True"):
        simulate_plan("pick_place", PP_START, [PlanStep("grasp", ("cup",))])
    with pytest.raises(RetreadError, match="did you mean 'place'"):
        simulate_plan("pick_place", PP_START, [PlanStep("plaice", ("cup", "target"))])
    with pytest.raises(RetreadError, match="called with"):
        simulate_plan("pick_place", PP_START, [PlanStep("reach", ("mug",))])


def test_planning_prints_nothing(capfd):
    plan("pick_place", PP_START)
    plan("open_door", DOOR_START)
    with pytest.raises(RetreadError):
        plan("pick_place", {**PP_START, "lifted": True})
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_import_prints_nothing():
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env.pop("GTPYHOP_QUIET", None)
    r = subprocess.run([sys.executable, "-c", "import retread.planning.htn"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT, env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout == "" and r.stderr == ""


def test_interleaved_tasks_and_gtpyhop_globals_restored():
    before = (gtp.current_domain, gtp.verbose, gtp._current_seek_plan)
    logged = len(gtp._get_global_logger().structured_handler.entries)
    mid_pp = {**PP_START, "near": True, "holding": True}
    mid_door = {**DOOR_START, "near_handle": True, "holding_handle": True}
    for _ in range(3):
        assert names(plan("pick_place", PP_START)) == PP_FULL
        assert names(plan("open_door", DOOR_START)) == DOOR_FULL
        assert names(plan("pick_place", mid_pp)) == PP_FULL[2:]
        assert names(plan("open_door", mid_door)) == DOOR_FULL[2:]
    assert (gtp.current_domain, gtp.verbose, gtp._current_seek_plan) == before
    assert len(gtp._get_global_logger().structured_handler.entries) == logged  # no log growth


def test_deterministic():
    mid = {**PP_START, "near": True}
    first = plan("pick_place", mid)
    assert all(plan("pick_place", dict(mid)) == first for _ in range(5))
    assert plan("open_door", DOOR_START) == plan("open_door", DOOR_START)


def test_fast():
    plan("pick_place", PP_START)
    n = 50
    t = time.perf_counter()
    for _ in range(n):
        plan("pick_place", PP_START)
        plan("open_door", DOOR_START)
    assert (time.perf_counter() - t) / (2 * n) < 0.010
