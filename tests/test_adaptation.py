"""Every adapter runs end to end on every adjacent kinematic pair (tiny budgets), plus goal selection,
caching, selection and bad input. Runs in a temporary copy of the zoo: the shipped one is never written."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import yaml

import retread.adaptation.adapters as adapters_module
from retread.adaptation.adapters import CHAIN_SUCCESS, ADAPTERS, PairToAdapt, get_adapter, pair_label, parse_context
from retread.adaptation.goals import centroid_goal, density_goal, median_goal
from retread.adaptation.library import Library
from retread.adaptation.selection import PlanModel, cached_in_plan, plan_context, repair, repair_plan
from retread.composability.distance import pose_distance
from retread.domains import get_domain
from retread.domains.training import adaptation_run_dir
from retread.errors import RetreadError
from retread.skills.option import TERM_BONUS
from retread.skills.zoo import short_id
from retread.stats import wilson_interval
from tiny import tiny_config

DOMAIN = "kinematic"
OPTIONS = ("reach", "grasp", "lift", "carry", "place")
PAIRS = list(zip(OPTIONS, OPTIONS[1:]))
SHIPPED = get_domain(DOMAIN).zoo_dir
needs_zoo = pytest.mark.skipif(
    not all((SHIPPED / o / "manifest.json").exists() for o in OPTIONS), reason="kinematic zoo not trained"
)
TINY_BUDGET = 400


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    root = tmp_path_factory.mktemp("zoo")
    for option in OPTIONS:
        shutil.copytree(SHIPPED / option, root / option)
    return Library.of(DOMAIN, zoo=root)


@pytest.fixture
def tiny(monkeypatch, tmp_path):
    monkeypatch.setattr(adapters_module, "option_config", tiny_config)
    monkeypatch.chdir(tmp_path)  # run directories go under runs/ here


@needs_zoo
@pytest.mark.parametrize("method", sorted(ADAPTERS))
def test_every_method_runs_on_every_pair(method, library, tiny):
    adapter = get_adapter(method)
    for upstream, downstream in PAIRS:
        result = adapter.adapt(library, upstream, downstream, TINY_BUDGET, measure_episodes=3, log=lambda _: None)
        assert result.samples <= TINY_BUDGET
        if not result.converged:  # a budget too small is reported, not hidden (a warm start may converge at once)
            assert result.samples == TINY_BUDGET and "never used as converged" in result.note
        manifest = library.entry(result.retrained, result.variant).manifest
        assert manifest["method"] == method and manifest["pair"] == [upstream, downstream]
        assert manifest["parents"][upstream] == library.entry(upstream).manifest["files"]["model.zip"]
        assert {"predicted", "measured", "verdict"} <= set(manifest["before"]) and manifest["after"]["measured"]["n"] == 3


@needs_zoo
def test_cached_adaptation_is_reused(library, tiny):
    adapter = get_adapter("origin")
    first = adapter.adapt(library, "lift", "carry", TINY_BUDGET, measure_episodes=2, log=lambda _: None)
    again = adapter.adapt(library, "lift", "carry", TINY_BUDGET, measure_episodes=2, log=lambda _: None)
    assert again.cached and again.variant == first.variant and again.samples == first.samples
    # the measured success is the manifest's, the prediction today's oracle's, not the one recorded with it
    manifest_path = first.entry.path / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["after"]["predicted"] = -1.0
    manifest_path.write_text(json.dumps(manifest))
    third = adapter.adapt(library, "lift", "carry", TINY_BUDGET, measure_episodes=2, log=lambda _: None)
    assert third.after["predicted"] == pytest.approx(first.after["predicted"])
    assert third.after["measured"] == first.after["measured"]


@needs_zoo
def test_unconverged_adaptation_is_never_used(library, tiny):
    from retread.planning.predict import predict

    pairs = [p for p in predict("pick_place", DOMAIN).pairs if (p.upstream, p.downstream) == ("reach", "grasp")]
    pairs[0].verdict = "not composable"  # whatever the oracle says, force a repair
    fixed = repair(library, pairs, "origin", TINY_BUDGET, measure_episodes=2, log=lambda _: None)
    assert fixed.variants == {} and "did not converge" in fixed.reasons[0]


@needs_zoo
def test_result_method_in_context_trains_the_upstream_from_where_the_option_before_it_ends(library, tiny):
    from scipy.spatial import cKDTree

    adapted = get_adapter("rm-centroid").adapt(library, "carry", "place", TINY_BUDGET, context=(("lift", None),),
                                               measure_episodes=2, log=lambda _: None)
    assert adapted.variant == "carry__rm-centroid__lift-carry-place" and adapted.context == (("lift", None),)
    manifest = adapted.entry.manifest
    assert manifest["context"] == [["lift", None]] and "--after lift" in manifest["command"]
    assert manifest["parents"]["lift"] == library.entry("lift").manifest["files"]["model.zip"]
    lift_ends = library.record("lift").successful_ends().states
    starts = library.record("carry", adapted.variant).origin.states
    assert np.all(cKDTree(lift_ends).query(starts)[0] < 1e-9)  # every carry episode started at a real lift end
    again = get_adapter("rm-centroid").adapt(library, "carry", "place", TINY_BUDGET, context=(("lift", None),),
                                             measure_episodes=2, log=lambda _: None)
    assert again.cached and again.variant == adapted.variant


@needs_zoo
def test_a_longer_context_is_rolled_out_and_a_downstream_method_trains_from_where_the_upstream_ends_after_it(library, tiny):
    from scipy.spatial import cKDTree

    context = parse_context(library, "grasp, lift")
    assert context == (("grasp", None), ("lift", None))
    adapted = get_adapter("origin").adapt(library, "carry", "place", TINY_BUDGET, context=context, measure_episodes=2,
                                          log=lambda _: None)
    assert adapted.variant == "place__origin__grasp-lift-carry-place"
    manifest = adapted.entry.manifest
    assert manifest["context"] == [["grasp", None], ["lift", None]] and "--after grasp,lift" in manifest["command"]
    assert {"grasp", "lift", "carry", "place"} <= set(manifest["parents"])
    assert pair_label(library, manifest) == "grasp→lift→carry→place"
    run_dir = adaptation_run_dir(library.domain, adapted.variant, 0)
    with np.load(run_dir / "start_pools.npz") as pools:
        carry_ends = pools["upstream_ends"]
    starts = library.record("place", adapted.variant).origin.states
    assert np.all(cKDTree(carry_ends).query(starts)[0] < 1e-9)  # every place episode started where carry really ended
    again = get_adapter("origin").adapt(library, "carry", "place", TINY_BUDGET, context=context, measure_episodes=2,
                                        log=lambda _: None)
    assert again.cached and again.variant == adapted.variant
    # with no budget at all (retread run's default: only what the zoo has) the zoo's entry is reused too
    assert get_adapter("origin").adapt(library, "carry", "place", 0, context=context, log=lambda _: None).cached
    # a resume reuses the saved states only if the same policies made them
    ctx = PairToAdapt(library, library.record("carry"), library.record("place"), 0, context=context)
    said = []
    assert np.array_equal(ctx.start_pools(run_dir, "downstream", 3, log=said.append).upstream_ends, carry_ends) and not said
    with np.load(run_dir / "start_pools.npz") as pools:
        arrays = dict(pools)
    np.savez(run_dir / "start_pools.npz", **arrays | {"made_from": np.array(["0" * 64] * 3)})
    ctx.start_pools(run_dir, "downstream", 3, log=said.append)
    assert "rolled out from other policies" in said[0]


@needs_zoo
def test_the_plan_context_is_every_option_before_the_upstream_and_a_tail_made_adaptation_counts(library, tiny):
    from retread.planning.predict import predict

    pairs = predict("pick_place", DOMAIN).pairs
    assert plan_context(pairs, 0, {}) is None
    assert plan_context(pairs, 3, {"grasp": "grasp__x"}) == (("reach", None), ("grasp", "grasp__x"), ("lift", None))
    for p in pairs:
        p.verdict = "not composable" if p.upstream == "carry" else "composable"
    planned = repair(library, pairs, "rm-centroid", 50_000, train=False, log=lambda _: None)
    assert planned.missing[0].endswith("--after reach,grasp,lift")
    in_lift_context = get_adapter("rm-centroid").adapt(library, "carry", "place", TINY_BUDGET, context=(("lift", None),),
                                                       measure_episodes=2, log=lambda _: None)
    _pretend_converged(in_lift_context.entry)
    full = plan_context(pairs, 3, {})
    entry, made_in = cached_in_plan(library, get_adapter("rm-centroid"), pairs[3], None, full, TINY_BUDGET)
    assert (entry.path, made_in) == (in_lift_context.entry.path, (("lift", None),))
    fixed = repair(library, pairs, "rm-centroid", TINY_BUDGET, train=False, log=lambda _: None)
    assert fixed.variants == {"carry": in_lift_context.variant} and not fixed.missing
    assert "made in part of the plan's context, only lift before it" in fixed.reasons[0]


@needs_zoo
def test_repair_runs_result_methods_in_the_plans_context(library, tiny):
    from retread.planning.predict import predict

    pairs = [p for p in predict("pick_place", DOMAIN).pairs if p.upstream in ("lift", "carry")]
    for p in pairs:
        p.verdict = "composable" if p.upstream == "lift" else "not composable"
    planned = repair(library, pairs, "rm-median", 50_000, train=False, log=lambda _: None)
    assert planned.variants == {"carry": "carry__rm-median__lift-carry-place"}
    assert planned.missing == ["retread adapt carry place --method rm-median --budget 50000 --seed 0 "
                               "--domain kinematic --after lift"]
    # one made without the context that did not converge is no reason not to try in context
    get_adapter("rm-median").adapt(library, "carry", "place", TINY_BUDGET, measure_episodes=2, log=lambda _: None)
    again = repair(library, pairs, "rm-median", TINY_BUDGET, train=False, log=lambda _: None)
    assert again.missing and again.missing[0].endswith("--after lift")


@needs_zoo
def test_chain_finetune_trains_from_the_plans_starts_and_judges_its_bar_on_starts_it_never_trained_from(library, tiny,
                                                                                                         tmp_path):
    adapter = get_adapter("chain-finetune")
    pair = PairToAdapt(library, library.record("grasp"), library.record("lift"), 0, library.oracle(), None,
                       (("reach", None),))
    adapter.prepare(pair, tmp_path / "run", 60, log=lambda _: None)
    pool = pair.pools.upstream_ends  # where grasp really ends after live reaches
    job = adapter.job(pair)
    trained = job.make_env("train").start.parts[0].states  # the mix: the plan's starts and the own origin
    judged = job.make_env("eval").start.states
    assert len(trained) + len(judged) == len(pool) and 0.15 < len(judged) / len(pool) < 0.45
    assert not any(np.any(np.all(trained == row, axis=1)) for row in judged)
    adapted = adapter.adapt(library, "grasp", "lift", TINY_BUDGET, context=(("reach", None),), measure_episodes=2,
                            log=lambda _: None)
    assert adapted.variant == "lift__chain-finetune__reach-grasp-lift"
    config = yaml.safe_load((adaptation_run_dir(library.domain, adapted.variant, 0) / "config.yml").read_text())
    # the in-context bar, not the option's YAML, and no higher than lift reaches from its own origin
    own = library.record("lift").result.extras["success"].astype(bool)
    assert config["success_threshold"] == min(CHAIN_SUCCESS, wilson_interval(int(own.sum()), len(own))[0])
    assert config["failure_penalty"] == TERM_BONUS  # a violation ends the plan: it costs what a success earns


@needs_zoo
@pytest.mark.parametrize("method, lift, after", [
    ("chain-finetune", "lift__chain-finetune__reach-{grasp}-lift", " --after reach"),  # trained in context
    ("origin", "lift__origin__{grasp}-lift", ""),  # the paper's (its Section 5): a new downstream ends in a new result set
])
def test_a_method_for_every_pair_repairs_each_left_to_right_composable_or_not(library, tiny, method, lift, after):
    from retread.planning.predict import predict

    pairs = [p for p in predict("pick_place", DOMAIN).pairs if p.upstream in ("reach", "grasp")]
    for p in pairs:
        p.verdict = "composable"
    planned = repair(library, pairs, method, 50_000, train=False, log=lambda _: None)
    grasp = f"grasp__{method}__reach-grasp"
    assert planned.variants == {"grasp": grasp, "lift": lift.format(grasp=grasp)}
    assert planned.missing[1].endswith(f"--upstream-variant {grasp}{after}")
    assert repair(library, pairs, "rm-centroid", 50_000, train=False, log=lambda _: None).variants == {}  # only failing pairs


@needs_zoo
def test_a_warm_started_downstream_method_continues_the_adapted_downstream_the_plan_runs(tmp_path, tiny):
    """With ``downstream_variant`` origin-finetune continues that entry's policy, not the zoo's own option: its job,
    name, parents and command say so, and the chooser offers it for a plan that runs that entry."""
    from retread.adaptation.selection import candidates

    for option in OPTIONS:  # a zoo of its own: no other test's adaptations compete in the choice
        shutil.copytree(SHIPPED / option, tmp_path / "zoo" / option)
    library = Library.of(DOMAIN, zoo=tmp_path / "zoo")
    adapter, quiet = get_adapter("origin-finetune"), (lambda _: None)
    first = adapter.adapt(library, "carry", "place", TINY_BUDGET, measure_episodes=2, log=quiet).variant
    pair = PairToAdapt(library, library.record("carry"), library.record("place", first), 0, library.oracle(),
                       downstream_variant=first)
    adapter.prepare(pair, tmp_path / "run", 20, log=quiet)
    assert adapter.job(pair).warm_start == library.entry("place", first).path / "model.zip"
    own = library.record("place").result.extras["success"].astype(bool)  # the bar: the zoo's own option's, not first's
    assert get_adapter("chain-finetune").success_bar(pair) == min(CHAIN_SUCCESS, wilson_interval(int(own.sum()), len(own))[0])
    again = adapter.adapt(library, "carry", "place", TINY_BUDGET, downstream_variant=first, measure_episodes=2, log=quiet)
    assert again.variant == f"place__origin-finetune__carry-{first}"
    manifest = again.entry.manifest
    assert manifest["parents"]["place"] == library.entry("place", first).manifest["files"]["model.zip"]
    assert f"--downstream-variant {first}" in manifest["command"]
    _pretend_converged(again.entry)
    from retread.planning.predict import predict

    pairs = [p for p in predict("pick_place", DOMAIN).pairs if p.upstream == "carry"]
    offered = {c.variant: c.downstream_variant for c in candidates(PlanModel(library, pairs), {"place": first}, 0, False)}
    assert offered.get(again.variant) == first


def _pretend_converged(entry, measured_after: float | None = None):
    """Mark a tiny run converged in its manifest, optionally with the measured pair success after it."""
    path = entry.path / "manifest.json"
    manifest = json.loads(path.read_text())
    if measured_after is not None:
        manifest["after"]["measured"]["rate"] = measured_after
    path.write_text(json.dumps(manifest | {"converged": True}))


@needs_zoo
def test_an_adaptation_made_without_the_context_is_used_only_when_converged_and_the_upstream_is_not_adapted(tmp_path, tiny):
    from retread.planning.predict import predict

    for option in OPTIONS:  # a zoo of its own: no other test's adaptations compete in the choice
        shutil.copytree(SHIPPED / option, tmp_path / "zoo" / option)
    library = Library.of(DOMAIN, zoo=tmp_path / "zoo")
    pairs = [p for p in predict("pick_place", DOMAIN).pairs if p.upstream in ("lift", "carry")]
    for p in pairs:
        p.verdict = "not composable"
    without = get_adapter("rm-density").adapt(library, "carry", "place", TINY_BUDGET, measure_episodes=2, log=lambda _: None)
    _pretend_converged(without.entry)
    # the upstream of carry -> place is not adapted: the converged entry made without the context is reused
    only_carry = repair(library, pairs[1:], "rm-density", TINY_BUDGET, train=False, log=lambda _: None)
    assert only_carry.variants == {"carry": "carry__rm-density__carry-place"}
    # once lift -> carry was repaired by a new carry trained from lift's ends, reusing it would undo that: train in context
    density, context = get_adapter("rm-density"), (("lift", None),)
    entry, made_in = cached_in_plan(library, density, pairs[1], None, context, TINY_BUDGET)
    assert (entry.path, made_in) == (without.entry.path, None)
    assert cached_in_plan(library, density, pairs[1], "carry__origin__lift-carry", context, TINY_BUDGET) == (None, context)


@needs_zoo
def test_an_unconverged_adaptation_waits_under_partial_and_moves_to_adapted_once_a_resume_converges(tmp_path, tiny,
                                                                                                     monkeypatch):
    for option in ("reach", "grasp"):
        shutil.copytree(SHIPPED / option, tmp_path / "zoo" / option)
    library = Library.of(DOMAIN, zoo=tmp_path / "zoo")
    adapter = get_adapter("origin")

    def succeeding_above(threshold):
        def config(*args, **kwargs):
            config = tiny_config(*args, **kwargs)
            config.success_threshold = threshold  # 2: the run cannot converge; 0: it converges at its first check
            return config
        return config

    monkeypatch.setattr(adapters_module, "option_config", succeeding_above(2.0))
    failed = adapter.adapt(library, "reach", "grasp", TINY_BUDGET, measure_episodes=2, log=lambda _: None)
    partial = tmp_path / "zoo" / "partial" / short_id(failed.variant)
    assert not failed.converged and failed.entry.path == partial and library.entry("grasp", failed.variant).path == partial
    assert adapter.reusable(library, "reach", "grasp", None, TINY_BUDGET) is not None  # final within its budget
    monkeypatch.setattr(adapters_module, "option_config", succeeding_above(0.0))
    resumed = adapter.adapt(library, "reach", "grasp", 2 * TINY_BUDGET, measure_episodes=2, log=lambda _: None)
    assert resumed.converged and resumed.samples > TINY_BUDGET  # continued from the run's checkpoint
    assert resumed.entry.path == tmp_path / "zoo" / "adapted" / short_id(failed.variant) and not partial.exists()


def _own_zoo(tmp_path) -> Library:
    """A zoo of the independent options alone: no other test's adaptations compete in the choice."""
    for option in OPTIONS:
        shutil.copytree(SHIPPED / option, tmp_path / "zoo" / option)
    return Library.of(DOMAIN, zoo=tmp_path / "zoo")


@needs_zoo
def test_a_pair_measured_in_the_plans_context_before_a_repair_replaces_its_a_priori_estimate(tmp_path, tiny):
    from retread.planning.predict import predict

    library = _own_zoo(tmp_path)
    pairs = predict("pick_place", DOMAIN).pairs
    a_priori = PlanModel(library, pairs).steps({})
    grasp = get_adapter("chain-finetune").adapt(library, "reach", "grasp", TINY_BUDGET, measure_episodes=2,
                                                log=lambda _: None)
    path = grasp.entry.path / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["before"]["measured"]["rate"] = 0.5 * a_priori[0].success
    path.write_text(json.dumps(manifest))
    steps = PlanModel(library, pairs).steps({})
    assert steps[1].success == pytest.approx(0.5) and grasp.variant in steps[1].source  # unrepaired, as measured
    assert [s.success for s in steps[2:]] == [s.success for s in a_priori[2:]]
    # a later pair: only as the plan runs it, after the same context and from the same adapted upstream
    lift = get_adapter("chain-finetune").adapt(library, "grasp", "lift", TINY_BUDGET, upstream_variant=grasp.variant,
                                               context=(("reach", None),), measure_episodes=2, log=lambda _: None)
    lift_path = lift.entry.path / "manifest.json"
    lift_manifest = json.loads(lift_path.read_text())
    lift_manifest["before"]["measured"]["rate"] = 0.3
    lift_path.write_text(json.dumps(lift_manifest))
    chained = PlanModel(library, pairs).steps({"grasp": grasp.variant})
    assert chained[1].success * chained[2].success == pytest.approx(0.3) and lift.variant in chained[2].source
    assert PlanModel(library, pairs).steps({})[2].success == pytest.approx(a_priori[2].success)
    # measured from other policies than the zoo's: not evidence of this plan
    path.write_text(json.dumps(manifest | {"parents": {"reach": "0" * 64, "grasp": "0" * 64}}))
    assert PlanModel(library, pairs).steps({})[1].success == pytest.approx(a_priori[1].success)


@needs_zoo
def test_the_plan_level_repair_stacks_a_downstream_adaptation_chained_from_a_result_repair_when_measured_better(tmp_path, tiny):
    from retread.planning.predict import predict

    library = _own_zoo(tmp_path)
    pairs = predict("pick_place", DOMAIN).pairs
    carry = get_adapter("rm-support-finetune").adapt(library, "carry", "place", TINY_BUDGET, measure_episodes=2, log=lambda _: None)
    _pretend_converged(carry.entry, measured_after=0.6)
    place = get_adapter("origin").adapt(library, "carry", "place", TINY_BUDGET, upstream_variant=carry.variant,
                                        measure_episodes=2, log=lambda _: None)
    assert place.variant == "place__origin__carry__rm-support-finetune__carry-place-place"
    quiet = dict(target=0.99, train=False, log=lambda _: None)
    _pretend_converged(place.entry, measured_after=0.5)  # worse than the upstream's repair alone: not used
    assert repair_plan(library, pairs, **quiet).variants == {"carry": carry.variant}
    _pretend_converged(place.entry, measured_after=0.9)
    # a method named by the caller is that method alone; auto stacks the chained one on it
    named = repair(library, pairs[3:], "rm-support-finetune", TINY_BUDGET, train=False, log=lambda _: None)
    assert named.variants == {"carry": carry.variant}
    fixed = repair_plan(library, pairs, **quiet)
    assert fixed.variants == {"carry": carry.variant, "place": place.variant}
    assert [a.variant for a in fixed.adaptations] == [carry.variant, place.variant] and fixed.adaptations[1].cached
    assert "place measured 90.0% as a pair with " + place.variant in fixed.reasons[1]
    # a place trained from the ends of another carry policy than the zoo's current one is not reused
    path = place.entry.path / "manifest.json"
    path.write_text(json.dumps(json.loads(path.read_text()) | {"parents": {"carry": "0" * 64}}))
    assert repair_plan(library, pairs, **quiet).variants == {"carry": carry.variant}


def _set_measured(entry, before: float | None, after: float) -> None:
    """Pretend a tiny run converged with these measured pair successes (``before`` None: not measured)."""
    path = entry.path / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["after"]["measured"]["rate"] = after
    if before is None:
        manifest["before"]["measured"]["n"] = 0
    path.write_text(json.dumps(manifest | {"converged": True}))


@needs_zoo
def test_the_plan_level_repair_judges_a_chain_by_its_whole_cached_chain_not_its_first_step(tmp_path, tiny):
    from retread.planning.predict import predict

    library = _own_zoo(tmp_path)
    pairs = predict("pick_place", DOMAIN).pairs[:2]  # reach → grasp → lift
    steps = PlanModel(library, pairs).steps({})
    grasp_lift = steps[1].success * steps[2].success  # the pair's a-priori success where the plan starts grasp
    quiet = dict(target=0.999, train=False, log=lambda _: None)
    chain = get_adapter("chain-finetune")
    grasp = chain.adapt(library, "reach", "grasp", TINY_BUDGET, measure_episodes=2, log=lambda _: None)
    _set_measured(grasp.entry, None, steps[0].success * steps[1].success)  # no gain by itself
    lift = chain.adapt(library, "grasp", "lift", TINY_BUDGET, upstream_variant=grasp.variant,
                       context=(("reach", None),), measure_episodes=2, log=lambda _: None)
    _set_measured(lift.entry, None, min(0.999, grasp_lift + 0.06))
    single = get_adapter("origin").adapt(library, "grasp", "lift", TINY_BUDGET, measure_episodes=2, log=lambda _: None)
    _set_measured(single.entry, None, min(0.999, grasp_lift + 0.03))  # the larger gain of a single step
    fixed = repair_plan(library, pairs, **quiet)
    assert fixed.variants == {"grasp": grasp.variant, "lift": lift.variant}
    assert [a.variant for a in fixed.adaptations] == [grasp.variant, lift.variant]
    assert "with what the zoo holds after it" in fixed.reasons[0]  # why a first step that gains nothing alone
    _set_measured(lift.entry, None, grasp_lift + 0.01)  # the chain's end now below the single step
    assert repair_plan(library, pairs, **quiet).variants == {"lift": single.variant}


@needs_zoo
def test_the_plan_level_repair_on_the_shipped_zoo_picks_the_weakest_links_and_says_why(library):
    from retread.planning.predict import predict

    shipped = Library.of(DOMAIN)
    fixed = repair_plan(shipped, predict("pick_place", DOMAIN).pairs, target=0.9, train=False, log=lambda _: None)
    # the two pairs the oracle flags, each with the zoo's converged repair; then it names what to train next
    assert fixed.variants == {"grasp": "grasp__origin-finetune__reach-grasp", "carry": "carry__rm-support__carry-place"}
    assert all("predicted task success" in r for r in fixed.reasons)
    assert "below the target 90%" in fixed.reasons[-1] and "`retread adapt " in fixed.reasons[-1]
    before, after = zip(*fixed.estimates)
    assert np.prod([s.success for s in after]) > 2 * np.prod([s.success for s in before])
    # a lower target stops as soon as it is reached
    first = repair_plan(shipped, predict("pick_place", DOMAIN).pairs, target=0.3, train=False, log=lambda _: None)
    assert len(first.variants) == 1 and "reaches the target 30%" in first.reasons[-1]


@needs_zoo
def test_the_plan_level_repair_refuses_an_impossible_target_and_a_budget_too_small(tmp_path, tiny):
    from retread.planning.predict import predict

    library = _own_zoo(tmp_path)
    pairs = predict("pick_place", DOMAIN).pairs
    ceiling = PlanModel(library, pairs).ceiling()
    with pytest.raises(RetreadError, match=rf"beyond these options: .*multiply to {100 * ceiling:.1f}%.*--target"):
        repair_plan(library, pairs, target=0.99, budget=100_000, log=lambda _: None)
    with pytest.raises(RetreadError, match="in \\(0, 1\\]"):
        repair_plan(library, pairs, target=1.5, log=lambda _: None)
    # a budget below every estimate trains nothing and says what the next repair needs
    fixed = repair_plan(library, pairs, target=0.5, budget=TINY_BUDGET, log=lambda _: None)
    assert fixed.variants == {} and fixed.adaptations == []
    assert f"needs more than the {TINY_BUDGET} samples left of --budget {TINY_BUDGET}" in fixed.reasons[-1]


@needs_zoo
def test_the_plan_level_repair_trains_the_best_gain_per_sample_within_the_budget(tmp_path, tiny):
    from retread.planning.predict import predict

    library = _own_zoo(tmp_path)
    pairs = predict("pick_place", DOMAIN).pairs
    model = PlanModel(library, pairs)
    from retread.adaptation.selection import candidates
    now = float(np.prod([s.success for s in model.steps({})]))
    best = max(candidates(model, {}, 10**9, True), key=lambda c: (c.success - now) / c.cost)
    fixed = repair_plan(library, pairs, target=0.5, budget=int(best.cost), log=lambda _: None)
    assert fixed.adaptations and fixed.adaptations[0].variant == best.variant
    assert fixed.adaptations[0].samples <= int(best.cost)


@needs_zoo
def test_the_plan_level_repair_trains_the_best_repairs_of_a_round_at_once_and_applies_the_one_measured_best(tmp_path,
                                                                                                           tiny,
                                                                                                           monkeypatch):
    """With two workers a round trains its two best repairs (by predicted gain per sample) of two different options,
    on shares of the budget left; it applies one and keeps the other in the zoo; the same jobs run on a process pool
    come back, in order, as the zoo's."""
    from retread.adaptation.selection import MIN_GAIN, AdaptJob, candidates, run_adapt_job
    from retread.experiments.evaluation.backends import repair_jobs_runner
    from retread.planning.predict import predict

    import retread.adaptation.selection as selection

    # each estimated at what a test can train, by a cost that still ranks them (a warm start is cheaper)
    monkeypatch.setattr(selection, "estimated_cost", lambda library, adapter, pair: (
        (400.0, "~400 (test)") if adapter.warm_starts else (600.0, "~600 (test)")))
    library = _own_zoo(tmp_path)
    pairs = predict("pick_place", DOMAIN).pairs
    model = PlanModel(library, pairs)
    now = float(np.prod([s.success for s in model.steps({})]))
    ranked = sorted((c for c in candidates(model, {}, 10**9, True) if c.success >= now + MIN_GAIN),
                    key=lambda c: (c.success - now) / c.cost, reverse=True)
    first = ranked[0]  # on one chain the second is another method for the same pair
    second = next(c for c in ranked if c.retrained != first.retrained and c.position == first.position)
    budget = int(first.cost + second.cost)
    rounds: list[list[AdaptJob]] = []

    def in_process(jobs):  # what a pool does, here, where the tiny config holds
        rounds.append(jobs)
        return [run_adapt_job(job, log=lambda _: None) for job in jobs]

    fixed = repair_plan(library, pairs, target=0.99 * PlanModel(library, pairs).ceiling(), budget=budget, parallel=2,
                        run_jobs=in_process, log=lambda _: None)
    made = [(job.method, job.upstream, job.downstream) for job in rounds[0]]
    assert made == [(c.adapter.name, c.pair.upstream, c.pair.downstream) for c in (first, second)]
    assert sum(job.budget for job in rounds[0]) <= budget
    assert sum(a.samples for a in fixed.adaptations if not a.cached) <= budget
    beside = [reason for reason in fixed.reasons if "trained beside" in reason]
    assert any(f"trained beside {a.variant}" in beside[0] for a in fixed.adaptations[:2])  # one applied, one beside it

    again = repair_jobs_runner("local", 2)(rounds[0])  # two spawned workers: each finds its repair in the zoo
    assert [a.variant for a in again] == [a.variant for a in fixed.adaptations[:2]] and all(a.cached for a in again)
    with pytest.raises(RetreadError, match="--workers 1 or more"):
        repair_plan(library, pairs, parallel=0, log=lambda _: None)
    with pytest.raises(RetreadError, match="unknown backend"):
        repair_jobs_runner("slurm", 2)


@needs_zoo
def test_bad_input(library, tiny, tmp_path):
    with pytest.raises(RetreadError, match="did you mean 'origin'"):
        get_adapter("orign")
    with pytest.raises(RetreadError, match="not adjacent"):
        get_adapter("origin").adapt(library, "reach", "carry", TINY_BUDGET, log=lambda _: None)
    with pytest.raises(RetreadError, match="cannot converge"):  # in a zoo without it: it would have to be trained
        get_adapter("origin").adapt(_own_zoo(tmp_path), "reach", "grasp", 50, log=lambda _: None)
    with pytest.raises(RetreadError, match="pass the options before it with --after"):
        get_adapter("rm-support").adapt(library, "carry", "place", TINY_BUDGET, upstream_variant="carry__x", log=lambda _: None)
    # an upstream method that warm-starts continues the adapted upstream the plan runs
    get_adapter("rm-suffix-finetune").check_chain("carry__x")
    with pytest.raises(RetreadError, match="not adjacent"):
        get_adapter("rm-support").adapt(library, "carry", "place", TINY_BUDGET, context=(("reach", None),), log=lambda _: None)
    with pytest.raises(RetreadError, match="no adapted option"):
        parse_context(library, "grasp,lift__no-such-entry")


# --- goal selection (paper section V.B) ---------------------------------------------------------------


def _identity_quats(n):
    return np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))


def test_centroid_goal_is_the_sample_nearest_the_mean():
    pos = np.array([[0, 0, 0], [1, 0, 0], [0.8, 0.1, 0], [2, 0, 0]], dtype=float)  # mean (0.95, 0.025, 0)
    assert centroid_goal(pos, _identity_quats(4)) == 1


def test_density_goal_sits_in_the_dense_cluster():
    rng = np.random.default_rng(0)
    dense = rng.normal(0.0, 0.01, size=(300, 3))
    sparse = rng.uniform(-1, 1, size=(300, 3))
    pos = np.vstack([sparse, dense])
    i = density_goal(pos, _identity_quats(len(pos)))
    assert np.linalg.norm(pos[i]) < 0.05


def test_median_goal_is_the_medoid():
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(400, 3))
    quat = rng.normal(size=(400, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    totals = [pose_distance(pos, quat, pos[i], quat[i]).sum() for i in range(len(pos))]
    assert median_goal(pos, quat) == int(np.argmin(totals))


@needs_zoo
def test_library_reverifies_an_entry_whose_files_changed(tmp_path):
    shutil.copytree(SHIPPED / "lift", tmp_path / "lift")
    library = Library.of(DOMAIN, tmp_path)
    first = library.entry("lift")
    assert library.entry("lift") is first  # unchanged files: verified once
    episodes = tmp_path / "lift" / "episodes.npz"
    raw = bytearray(episodes.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    episodes.write_bytes(bytes(raw))
    with pytest.raises(RetreadError, match="does not match the SHA-256"):
        library.entry("lift")


@needs_zoo
def test_library_sees_a_reprobed_entry(tmp_path):
    from retread.domains.training import reprobe
    from retread.skills.zoo import read_entry

    shutil.copytree(SHIPPED / "lift", tmp_path / "lift")
    library = Library.of(DOMAIN, tmp_path)
    assert "probes" not in library.entry("lift").manifest
    reprobe(library.domain, "lift", 5, zoo=tmp_path)
    assert library.entry("lift").manifest["probes"]["episodes"] == 5
    assert len(library.record("lift").episodes) == len(read_entry(tmp_path / "lift").sample_set("episodes"))


@needs_zoo
def test_a_result_methods_recorded_sets_run_the_option_as_a_plan_does(library, tiny, tmp_path, monkeypatch):
    """Trained to end at a goal pose, recorded stopped at TERM: where a plan really ends it."""
    import retread.domains.training as domain_training
    from retread.adaptation.tasks import GoalPoseTask
    from retread.domains.base import OptionTask
    from retread.domains.training import option_job, reprobe

    job = get_adapter("rm-centroid").job(_pair(library, "carry", "place", tmp_path))
    assert all(isinstance(job.make_env(p).task, GoalPoseTask) for p in ("train", "eval"))
    assert all(type(job.make_env(p).task) is OptionTask for p in ("record", "probe"))
    assert type(option_job(library.domain, "carry").make_env("record").task) is OptionTask

    adapted = get_adapter("rm-centroid").adapt(library, "carry", "place", TINY_BUDGET, measure_episodes=2, log=lambda _: None)
    zoo = tmp_path / "rerecorded"
    shutil.copytree(library.root, zoo)
    monkeypatch.setattr(domain_training, "option_config", tiny_config)
    entry, _ = reprobe(library.domain, "carry", 4, variant=adapted.variant, zoo=zoo, result_set=True)
    result = entry.sample_set("result")
    assert len(result) == tiny_config(library.domain, "carry").result_episodes
    assert entry.manifest["result_set"]["command"].endswith(f"--variant {adapted.variant} --result-set")
    ends = result.layout.view(result.features[result.extras["success"]])
    assert library.domain.spec("carry").holds("term", ends).all()
    with pytest.raises(RetreadError, match="already stops there"):
        reprobe(library.domain, "carry", 4, zoo=zoo, result_set=True)


def _pair(library, upstream, downstream, run_dir):
    pair = PairToAdapt(library, library.record(upstream), library.record(downstream), 0, library.oracle())
    pair.pools = pair.start_pools(run_dir, "upstream", 0)  # no context: the recorded sets, nothing rolled out
    return pair
