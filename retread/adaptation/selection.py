"""Repair a plan: choose and apply adapters so that the whole plan succeeds.

``method="auto"`` is the plan-level repair (:func:`repair_plan`): it chooses what
to retrain from the predicted success of the whole task, the weakest link first,
until the prediction reaches a target. A method named by the caller adapts, left
to right, each pair the oracle calls not composable (every pair, for a method trained in context), with that
method alone.

A method that retrains the upstream is run in the plan's context: the upstream
learns from where the options before it really leave it. A converged adaptation
made in a shorter tail of that context (the options just before the upstream,
rolled out from the first of them) counts as in context, and the reason says
so; one made without any context is still reused while the upstream is
not already adapted, and the reason says so.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from retread.adaptation.adapters import (ADAPTERS, Adaptation, Adapter, Context, as_context, check_target,
                                         context_path, context_suffixes, final, get_adapter, minimum_budget)
from retread.adaptation.library import Library
from retread.adaptation.plans import PlanLedger
from retread.composability.oracle import PairPrediction
from retread.defaults import DEFAULT_REPAIR_BUDGET, DEFAULT_TARGET
from retread.errors import RetreadError, choose
from retread.skills.zoo import ZooEntry, adapted_manifests


def method_names() -> tuple[str, ...]:
    """What a repair's ``method`` may be: none, auto or an adapter, built in or registered."""
    return ("none", "auto", *ADAPTERS)


# A warm-started policy starts close to the answer; until the zoo has measured it, assume it needs this share.
WARM_START_COST = 0.5


@dataclass
class Repair:
    variants: dict[str, str] = field(default_factory=dict)  # option -> adapted zoo entry used in execution
    adaptations: list[Adaptation] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)  # ``retread adapt`` commands still to run (``train=False``)
    # the plan-level repair's estimate of each step, (before, after); see :class:`PlanModel`
    estimates: list[tuple["StepEstimate", "StepEstimate"]] = field(default_factory=list)


def estimated_cost(library: Library, adapter: Adapter, pair: PairPrediction) -> tuple[float, str]:
    """Samples an adaptation not yet in the zoo is expected to need."""
    retrained = library.entry(adapter.retrained(pair.upstream, pair.downstream)).manifest
    samples = retrained.get("samples_to_convergence") or retrained["steps"]
    if adapter.warm_starts:
        return WARM_START_COST * samples, f"~{WARM_START_COST:.0%} of {samples} (warm start)"
    return float(samples), f"~{samples} (independent training of {adapter.retrained(pair.upstream, pair.downstream)})"


def chain_of(adapter: Adapter, upstream_variant: str | None, context: Context | None):
    """What ``adapter`` chains from in the plan: an adapted upstream (downstream methods; both, for one trained in
    context) or the context (result methods)."""
    if adapter.retrains == "upstream":
        return None, context
    return upstream_variant, context if adapter.in_context else None


def cached_in_plan(library: Library, adapter: Adapter, pair: PairPrediction, upstream_variant: str | None,
                   context: Context | None, budget: int | None, then: Context | None = None,
                   downstream_variant: str | None = None) -> tuple[ZooEntry | None, Context | None]:
    """The zoo's final adaptation of this pair for the plan (None: train or resume one), and the context it was
    (or is to be) made in; ``then`` and ``downstream_variant``: the options after the pair and the adapted downstream
    it was made against (methods that plan ahead).

    In order: converged in context, the whole context first, then its shorter tails; converged without one, only
    while the upstream is not already adapted (an upstream trained from its own origin would undo the previous
    pair's repair); failed in the whole context within ``budget``."""
    up_variant, chain = chain_of(adapter, upstream_variant, context)
    if adapter.in_context:  # made from starts the plan produces, or not at all
        entry = adapter.cached(library, pair.upstream, pair.downstream, up_variant, chain, then, downstream_variant)
        return (entry if entry is not None and final(entry, budget) else None), chain
    for tail in context_suffixes(chain):
        entry = adapter.cached(library, pair.upstream, pair.downstream, up_variant, tail, then, downstream_variant)
        if entry is not None and entry.manifest["converged"]:
            return entry, tail
    if chain is not None and upstream_variant is None:
        without = adapter.cached(library, pair.upstream, pair.downstream, up_variant, None, then, downstream_variant)
        if without is not None and without.manifest["converged"]:
            return without, None
    entry = adapter.cached(library, pair.upstream, pair.downstream, up_variant, chain, then, downstream_variant)
    return (entry if entry is not None and final(entry, budget) else None), chain


def context_note(made_in: Context | None, chain: Context | None) -> str:
    """What a reason adds when an adaptation was made in less than the plan's context ``chain``."""
    if made_in == chain:
        return ""
    if made_in is None:
        return f" (made without the plan's context, {context_path(chain)} before it)"
    return f" (made in part of the plan's context, only {context_path(made_in)} before it)"


def repair(library: Library, pairs: list[PairPrediction], method: str, budget: int, *, seed: int = 0,
           measure_episodes: int = 100, train: bool = True, target: float = DEFAULT_TARGET, log=print) -> Repair:
    """Repair the plan whose adjacent pairs are ``pairs``: :func:`repair_plan` for ``auto``, else adapt, left to
    right, each pair the oracle calls not composable (every pair, for a method that says so: ``every_pair``) with
    ``method``.

    With ``train=False`` nothing is trained: for a named method, an adaptation the zoo cannot supply goes into
    ``missing`` as the command that makes it, and later pairs are named as if it had converged; ``auto`` then
    uses only what the zoo holds and names the next repair to train in its reasons (and in ``missing`` when the
    zoo has nothing for the plan at all).
    """
    choose("method", method, method_names())
    if method == "auto":
        return repair_plan(library, pairs, target=target, budget=budget, seed=seed, train=train,
                           measure_episodes=measure_episodes, log=log)
    out = Repair()
    if method == "none":
        return out
    adapter = get_adapter(method)
    for position, pair in enumerate(pairs):
        if pair.verdict == "composable" and not adapter.every_pair:
            continue
        upstream_variant = out.variants.get(pair.upstream)
        context = plan_context(pairs, position, out.variants)
        against = (plan_rest(pairs, position, out.variants) if adapter.plans_ahead else None,
                   out.variants.get(pair.downstream) if adapter.uses_downstream_variant else None)
        why = f"{method}: chosen by the caller"
        up_variant, chain = chain_of(adapter, upstream_variant, context)
        # an upstream retrained from the context's ends supersedes an earlier adaptation of it: it starts there too
        entry, made_in = cached_in_plan(library, adapter, pair, upstream_variant, context, budget, *against)
        if entry is not None and made_in != chain:
            why += context_note(made_in, chain)
            chain = made_in  # reuse the zoo's converged adaptation made in less of the context rather than train another
        if not train and adapter.reusable(library, pair.upstream, pair.downstream, up_variant, budget, chain, *against) is None:
            out.missing.append(adapter.command(library, pair.upstream, pair.downstream, budget, seed, up_variant, chain, *against))
            out.variants[adapter.retrained(pair.upstream, pair.downstream)] = adapter.variant(
                pair.upstream, pair.downstream, up_variant, chain, *against)
            continue
        adaptation = adapter.adapt(library, pair.upstream, pair.downstream, budget, seed=seed, upstream_variant=up_variant,
                                   context=chain, measure_episodes=measure_episodes, log=log, then=against[0],
                                   downstream_variant=against[1])
        out.adaptations.append(adaptation)
        if adaptation.converged:
            out.variants[adaptation.retrained] = adaptation.variant
            out.reasons.append(f"{pair.upstream} → {pair.downstream}: {why}")
        else:
            out.reasons.append(f"{pair.upstream} → {pair.downstream}: {adapter.name} did not converge in {budget} steps; "
                               "kept the independent option")
    return out


def plan_context(pairs: list[PairPrediction], position: int, variants: dict[str, str]) -> Context | None:
    """The options a plan runs before ``pairs[position]``'s upstream, with the variants repaired so far: the unbroken
    run of pairs before it (pairs of one plan, in order)."""
    start = position
    while start > 0 and pairs[start - 1].downstream == pairs[start].upstream:
        start -= 1
    return tuple((p.upstream, variants.get(p.upstream)) for p in pairs[start:position]) or None


def plan_rest(pairs: list[PairPrediction], position: int, variants: dict[str, str]) -> Context | None:
    """The options a plan runs after ``pairs[position]``'s downstream, with the variants repaired so far: the
    unbroken run of pairs after it."""
    end = position
    while end + 1 < len(pairs) and pairs[end + 1].upstream == pairs[end].downstream:
        end += 1
    return tuple((p.downstream, variants.get(p.downstream)) for p in pairs[position + 1:end + 1]) or None


# --- the plan-level repair ----------------------------------------------------------------------------------------
# A repair has to raise the predicted task success by at least this much to be worth applying (noise in the estimate).
MIN_GAIN = 0.005
MIN_SUGGESTED_BUDGET = 20_000


@dataclass
class StepEstimate:
    """P(a plan step's option succeeds | the plan reached it), and where the number comes from."""

    option: str
    success: float
    source: str  # "predicted" (the oracle, a priori) or what measured it


@dataclass
class Candidate:
    """One repair the plan could make: an adapter on one of its pairs, cached in the zoo or to train."""

    adapter: Adapter
    pair: PairPrediction
    position: int  # of the pair in the plan
    upstream_variant: str | None
    context: Context | None  # the context it was (or is to be) made in
    then: Context | None  # the options after the pair it was (or is to be) made against (methods that plan ahead)
    variant: str
    cost: float  # samples still to spend: 0 for a converged entry in the zoo
    cost_why: str
    steps: list[StepEstimate]
    base: dict[str, str]  # the plan's variants it is applied to
    downstream_variant: str | None = None  # the adapted downstream it was (or is to be) made against (plans ahead)

    @property
    def cached(self) -> bool:
        return self.cost == 0

    @property
    def success(self) -> float:
        return task_success(self.steps)

    @property
    def retrained(self) -> str:
        return self.adapter.retrained(self.pair.upstream, self.pair.downstream)


def task_success(steps: list[StepEstimate]) -> float:
    return float(np.prod([s.success for s in steps]))


class PlanModel:
    """The chooser's estimate of a plan's success: the product of its steps' conditional successes.

    A step's estimate is the oracle's, a priori (each option's own recorded episodes), unless the pair was measured
    as the plan runs it (:meth:`measured_pair`: after the adaptation the plan runs for it, or before one made in the
    plan's context from the same policies), and then the downstream's conditional is the pair's measured success over the upstream's (the pair's success stands for both
    when the upstream's estimate is below it, so the product is the measured pair's). The oracle cannot judge an
    adaptation fairly: a result method is trained to end where the downstream's competence model predicts success,
    so that model rates its ends highly whether or not they are good (Kinova3 RM-Support-finetune carry made after
    lift, its sets recorded where a plan stops it: 95.6 % predicted, 47.5 % measured), and a downstream retrained
    from a retrained upstream's ends is predicted below the upstream's repair alone and measured far above it
    (87.6 % against 91.5 %).
    """

    def __init__(self, library: Library, pairs: list[PairPrediction], seed: int = 0):
        self.library, self.pairs = library, pairs
        self.options = [pairs[0].upstream, *(p.downstream for p in pairs)]
        self.oracle = library.oracle(seed=seed)
        self._records: dict[tuple[str, str | None], object] = {}  # one record per entry: the oracle fits each once
        self._steps: dict[tuple, list[StepEstimate]] = {}

    def record(self, option: str, variant: str | None):
        key = (option, variant)
        if key not in self._records:
            self._records[key] = self.library.record(option, variant)
        return self._records[key]

    def steps(self, variants: dict[str, str]) -> list[StepEstimate]:
        key = tuple(sorted(variants.items()))
        if key not in self._steps:
            self._steps[key] = self._estimate(variants)
        return list(self._steps[key])

    def _estimate(self, variants: dict[str, str]) -> list[StepEstimate]:
        prefix, _ = self.oracle.chain([self.record(o, variants.get(o)) for o in self.options])
        steps = [StepEstimate(self.options[0], prefix[0], "predicted")]
        for k in range(1, len(prefix)):
            steps.append(StepEstimate(self.options[k], prefix[k] / prefix[k - 1] if prefix[k - 1] > 0 else 0.0,
                                      "predicted"))
        for position, pair in enumerate(self.pairs):
            measured, source = self.measured_pair(pair, position, variants)
            if measured.get("n"):
                rate = measured["rate"]
                upstream = steps[position].success
                if rate <= upstream:
                    steps[position + 1] = StepEstimate(pair.downstream, rate / upstream, source)
                else:  # the upstream succeeds more often than its estimate: the pair's rate stands for both
                    steps[position] = StepEstimate(pair.upstream, rate, source)
                    steps[position + 1] = StepEstimate(pair.downstream, 1.0, source)
        return steps

    def measured_pair(self, pair: PairPrediction, position: int, variants: dict[str, str]) -> tuple[dict, str]:
        """The pair's measured success as ``variants`` run it, and what measured it ({} if nothing did): after the
        adaptation the plan runs for it (its manifest), or else before one made from the same policies, starting
        where the plan really starts the upstream, which measured the pair as the plan runs it now.

        The second matters where the a-priori estimate is furthest off, in the chain (Kinova3 lift after the chain
        grasp: 98.5 % predicted, 91.0 % measured before its chain-finetune repair), so that a repair of the step is
        weighed against what the step really does."""
        entry = self.pair_entry(pair, variants)
        if entry is not None:
            measured = entry.manifest.get("after", {}).get("measured", {})
            return measured, f"measured {measured.get('rate', 0):.1%} as a pair with {entry.name}"
        if variants.get(pair.downstream) is not None:
            return {}, ""
        context, upstream_variant = plan_context(self.pairs, position, variants), variants.get(pair.upstream)
        for m in self.adapted:
            adapter = ADAPTERS.get(m["method"])
            measured = m.get("before", {}).get("measured", {})
            if (adapter is None or m.get("pair") != [pair.upstream, pair.downstream] or not measured.get("n")
                    or as_context(m.get("context")) != context):
                continue
            chained_from = m.get("upstream_variant") if adapter.retrains == "downstream" else None
            if chained_from == upstream_variant and adapter.cached(self.library, pair.upstream, pair.downstream,
                                                                   chained_from, context, as_context(m.get("then")),
                                                                   m.get("downstream_variant")):
                return measured, f"measured {measured['rate']:.1%} as a pair in the plan's context, before {m['name']}"
        return {}, ""

    def forget(self) -> None:
        """Drop what was read from the zoo's adaptations, after one was added."""
        self._steps.clear()
        self.__dict__.pop("adapted", None)

    @cached_property
    def adapted(self) -> list[dict]:
        """The manifest of every adaptation in the zoo, converged or not, most measured first."""
        manifests = [json.loads(path.read_text()) for path in adapted_manifests(self.library.root)]
        return sorted(manifests, key=lambda m: -m.get("before", {}).get("measured", {}).get("n", 0))

    def pair_entry(self, pair: PairPrediction, variants: dict[str, str]) -> ZooEntry | None:
        """The adapted entry that repaired ``pair`` in ``variants``: the downstream's if it was made for this pair
        (it was measured with whatever upstream it chains from), else the upstream's."""
        for option in (pair.downstream, pair.upstream):
            variant = variants.get(option)
            if variant is not None:
                entry = self.library.entry(option, variant)
                if entry.manifest.get("pair") == [pair.upstream, pair.downstream]:
                    return entry
        return None

    def ceiling(self) -> float:
        """The most the chooser's model lets repairs reach: every option at its own-origin success."""
        return float(np.prod([self.record(o, None).own_success() for o in self.options]))

    def valid(self, variants: dict[str, str]) -> dict[str, str]:
        """``variants`` without the entries made from policies the plan no longer runs (a retrained option before
        them, or a context that is not the plan's), repeated until none is dropped."""
        variants = dict(variants)
        while True:
            stale = [o for o, v in variants.items() if not self._made_for(self.library.entry(o, v), variants)]
            if not stale:
                return variants
            for option in stale:
                del variants[option]

    def _made_for(self, entry: ZooEntry, variants: dict[str, str]) -> bool:
        m = entry.manifest
        adapter, (upstream, downstream) = ADAPTERS[m["method"]], m["pair"]
        position = next((i for i, p in enumerate(self.pairs) if (p.upstream, p.downstream) == (upstream, downstream)), None)
        if position is None:
            return False
        made_in, then = as_context(m.get("context")), as_context(m.get("then"))
        plan = plan_context(self.pairs, position, variants)
        if made_in is not None and made_in not in context_suffixes(plan):
            return False
        if adapter.retrains == "downstream" and m.get("upstream_variant") != variants.get(upstream):
            return False
        if adapter.plans_ahead and (then, m.get("downstream_variant")) != (plan_rest(self.pairs, position, variants),
                                                                           variants.get(downstream)):
            return False  # made against options the plan no longer runs from the pair's downstream on
        return adapter.cached(self.library, upstream, downstream, m.get("upstream_variant"), made_in, then,
                              m.get("downstream_variant")) is not None


def candidates(model: PlanModel, variants: dict[str, str], budget_left: int, train: bool) -> list[Candidate]:
    """Every adapter on every pair of the plan: each converged entry the zoo has for it as the plan would run it, and
    (with ``train``) one to train in the whole plan context, if its estimated cost fits ``budget_left``."""
    library, out = model.library, []
    for position, pair in enumerate(model.pairs):
        context = plan_context(model.pairs, position, variants)
        for adapter in ADAPTERS.values():
            up_variant = variants.get(pair.upstream) if adapter.retrains == "downstream" else None
            then = plan_rest(model.pairs, position, variants) if adapter.plans_ahead else None
            # planning ahead: against the downstream the plan runs; warm-started: from the downstream's own policy,
            # or from the variant the plan runs (a repair of a repair); a new one is trained from the first
            built_on = ([variants.get(pair.downstream)] if adapter.plans_ahead
                        else list(dict.fromkeys([None, variants.get(pair.downstream)])) if adapter.uses_downstream_variant
                        else [None])
            made = [context] if adapter.in_context else [*context_suffixes(context), None]
            for down_variant in built_on:
                for made_in in made:
                    entry = adapter.cached(library, pair.upstream, pair.downstream, up_variant, made_in, then, down_variant)
                    if entry is None or not entry.manifest["converged"]:
                        continue
                    trial = model.valid(variants | {entry.option: entry.name})
                    if trial.get(entry.option) == entry.name:
                        out.append(Candidate(adapter, pair, position, up_variant, made_in, then, entry.name, 0,
                                             "in the zoo", model.steps(trial), variants, down_variant))
            down_variant = built_on[0]
            name = adapter.variant(pair.upstream, pair.downstream, up_variant, context, then, down_variant)
            if not train or adapter.reusable(library, pair.upstream, pair.downstream, up_variant, budget_left, context, then,
                                             down_variant):
                continue  # cached already (above), or failed within this budget: a larger --budget resumes it
            cost, cost_why = estimated_cost(library, adapter, pair)
            if cost > budget_left:
                continue
            steps = model.steps(model.valid(variants))
            for k, option in ((position, pair.upstream), (position + 1, pair.downstream)):
                if k == position + 1 or adapter.retrains == "upstream":  # a repaired pair: both at their own success
                    steps[k] = StepEstimate(option, model.record(option, None).own_success(), "its own success, once repaired")
            out.append(Candidate(adapter, pair, position, up_variant, context, then, name, cost, cost_why, steps, variants,
                                 down_variant))
    return out


def reach(model: PlanModel, candidate: Candidate) -> float:
    """What a cached repair leads to: a result method is judged with the downstream adaptation the zoo has chained
    from it (an upstream ending in new places is often finished by one), a method trained in context with the rest
    of its chain the zoo holds (each step made after the one before), any other repair by itself. Judged with any
    cached repair ahead, a repair that adds nothing won on the noise of the one after it (Kinova3: grasp retrained
    by Origin, 0.1 point, ahead of the carry → place repair it did not need); judged alone, the first step of a
    chain loses to a repair that the chain replaces (Kinova3: the chain grasp, 2 points on its pair, against the
    carry → place repair made after the independent lift)."""
    if candidate.adapter.retrains != "upstream" and not candidate.adapter.in_context:
        return candidate.success
    after = [c for c in candidates(model, candidate_variants(model, candidate), 0, False) if c.cached]
    if candidate.adapter.retrains == "upstream":
        return max([candidate.success, *(c.success for c in after
                                         if c.position == candidate.position and c.upstream_variant == candidate.variant)])
    return max([candidate.success, *(reach(model, c) for c in after
                                     if c.adapter is candidate.adapter and c.position == candidate.position + 1)])


def candidate_variants(model: PlanModel, candidate: Candidate) -> dict[str, str]:
    return model.valid(candidate.base | {candidate.retrained: candidate.variant})


def describe_candidate(c: Candidate, before: float) -> str:
    where = (f" (made after {context_path(c.context)})" if c.context else "") + \
        (f" (against {context_path(c.then)} after it)" if c.then else "")
    source = c.steps[c.position + 1].source
    cost = ("in the zoo" if c.cached
            else f"{c.cost_why} samples, {(c.success - before) * 100 / c.cost * 1e4:.1f} points per 10 k samples")
    return (f"{c.pair.upstream} → {c.pair.downstream}: {c.adapter.name}{where}, {cost}: predicted task success "
            f"{before:.1%} → {c.success:.1%} ({c.pair.downstream} {source})")


@dataclass(frozen=True)
class AdaptJob:
    """One repair to train, by name, so that another process (or machine) can run it: :func:`run_adapt_job`."""

    domain: str
    zoo: str | None  # None: the domain's shipped zoo
    method: str
    upstream: str
    downstream: str
    budget: int
    seed: int
    upstream_variant: str | None
    context: Context | None
    then: Context | None
    downstream_variant: str | None
    measure_episodes: int
    target: float

    @classmethod
    def of(cls, library: Library, candidate: "Candidate", budget: int, seed: int, measure_episodes: int,
           target: float) -> "AdaptJob":
        return cls(library.domain.name, str(library.zoo) if library.zoo is not None else None, candidate.adapter.name,
                   candidate.pair.upstream, candidate.pair.downstream, budget, seed, candidate.upstream_variant,
                   candidate.context, candidate.then, candidate.downstream_variant, measure_episodes, target)


def run_adapt_job(job: AdaptJob, library: Library | None = None, log=None) -> Adaptation:
    """Train (or resume, or reuse from the zoo) one repair; a worker builds its own library, and prefixes its log."""
    if library is None:
        library = Library.of(job.domain, zoo=Path(job.zoo) if job.zoo else None)
    if log is None:
        label = f"[{job.method} {job.upstream}→{job.downstream}]"
        log = lambda message: print(f"{label} {message}", flush=True)  # noqa: E731
    return get_adapter(job.method).adapt(library, job.upstream, job.downstream, job.budget, seed=job.seed,
                                         upstream_variant=job.upstream_variant, context=job.context, then=job.then,
                                         downstream_variant=job.downstream_variant,
                                         measure_episodes=job.measure_episodes, target=job.target, log=log)


def repair_plan(library: Library, pairs: list[PairPrediction], *, target: float = DEFAULT_TARGET, budget: int = DEFAULT_REPAIR_BUDGET,
                seed: int = 0, train: bool = True, measure_episodes: int = 100, log=print, parallel: int = 1,
                run_jobs=None) -> Repair:
    """Repair the plan whose adjacent pairs are ``pairs`` until its predicted success reaches ``target``.

    Greedy, weakest link first: each round applies the repair with the largest predicted gain in task success
    (:class:`PlanModel`) among the converged ones in the zoo, which cost nothing; when none raises it, the one
    with the largest predicted gain per sample among those to train (``train``), each trained in the whole plan's
    context within what is left of ``budget`` env steps. Stops at the target, when nothing raises the prediction
    or when the budget is spent; every decision goes into ``reasons``. With ``train``, a target above what the
    options can reach (:meth:`PlanModel.ceiling`) is refused before anything is trained.

    ``parallel`` > 1 trains up to ``parallel`` repairs of a round at once (:func:`round_batch`: other methods for
    the best one's pair, or repairs independent of it), with ``run_jobs`` (a list of :class:`AdaptJob` in, their
    :class:`Adaptation` out, in order: a process pool or a cluster), each on its share of the budget left, and
    applies the one measured best; the others stay in the zoo, weighed in later rounds as the cached repairs they
    now are (an alternative to the applied one, made from the options it replaced, no longer counts)."""
    check_target(target)
    if parallel < 1:
        raise RetreadError(f"--workers {parallel}: a repair needs at least one worker; pass --workers 1 or more")
    out, model = Repair(), PlanModel(library, pairs, seed)
    ceiling = model.ceiling()
    if train and target > ceiling:
        weakest = min(model.options, key=lambda o: model.record(o, None).own_success())
        raise RetreadError(
            f"a task success of {target:.0%} is beyond these options: their own-origin success rates multiply to "
            f"{ceiling:.1%}, and a repair makes a pair at best as good as its two options; pass --target "
            f"{np.floor(ceiling * 100) / 100:.2f} or less, or retrain the weakest option ({weakest}) first "
            f"(`retread train {weakest} --domain {library.domain.name}`)")
    variants: dict[str, str] = {}
    spent, tried = 0, set()
    now = task_success(model.steps(variants))
    while now < target:
        # each repair is tried once: one that another later replaces is not brought back, so the loop ends
        pool = [c for c in candidates(model, variants, budget - spent, train) if c.variant not in tried]
        cached = [(reach(model, c), c) for c in pool if c.cached]
        cached = [(r, c) for r, c in cached if r >= now + MIN_GAIN]
        trainable = [c for c in pool if not c.cached and c.success >= now + MIN_GAIN]
        leads_to, best = (max(cached, key=lambda rc: rc[0]) if cached
                          else (None, max(trainable, key=lambda c: (c.success - now) / c.cost, default=None)))
        if best is None:
            out.reasons.append(_stop_reason(model, variants, now, target, budget, spent, train, seed, out))
            break
        if best.cached:  # asked for with the budget it was made with
            batch, budgets = [best], [library.entry(best.retrained, best.variant).manifest["budget"]]
        else:
            batch = round_batch(library, trainable, best, now, budget - spent, parallel)
            budgets = budget_shares(library, batch, budget - spent)
        jobs = [AdaptJob.of(library, c, b, seed, measure_episodes, target) for c, b in zip(batch, budgets)]
        if len(jobs) == 1 or run_jobs is None:
            adaptations = [run_adapt_job(job, library, log) for job in jobs]
        else:
            log(f"training {len(jobs)} repairs at once: " + "; ".join(describe_candidate(c, now) for c in batch))
            adaptations = run_jobs(jobs)
        out.adaptations.extend(adaptations)
        spent += sum(a.samples for a in adaptations if not a.cached)
        if not all(a.cached for a in adaptations):
            model.forget()  # each new entry measured its pair before and after: evidence for the next choice
        # each repair is tried once: one that did not converge is not resumed by a later round
        tried.update(c.variant for c, a in zip(batch, adaptations) if not a.converged)
        best, adaptation = max(((c, a) for c, a in zip(batch, adaptations) if a.converged),
                               key=lambda ca: task_success(model.steps(candidate_variants(model, ca[0]))),
                               default=(best, adaptations[0]))
        tried.add(best.variant)
        for other, made in zip(batch, adaptations):
            if other is not best:
                out.reasons.append(f"{describe_candidate(other, now)}; trained beside {best.variant}: "
                                   + ("kept in the zoo for the next rounds" if made.converged
                                      else f"did not converge in {made.samples} samples, not used"))
        if not adaptation.converged:
            out.reasons.append(f"{describe_candidate(best, now)}; did not converge in {adaptation.samples} samples, not used")
            continue
        after = candidate_variants(model, best)
        replaced = [v for o, v in variants.items() if after.get(o) != v]
        ahead = (f"; leads to {leads_to:.1%} with what the zoo holds after it"
                 if leads_to is not None and leads_to > best.success + MIN_GAIN else "")
        out.reasons.append(describe_candidate(best, now) + ahead + (f"; replaces {', '.join(replaced)}" if replaced else ""))
        variants = after
        now = task_success(model.steps(variants))
    else:
        out.reasons.append(f"predicted task success {now:.1%} reaches the target {target:.0%}"
                           + (f" ({spent} samples trained)" if spent else ""))
    out.variants = measured_choice(model, variants, out.reasons)
    out.estimates = list(zip(model.steps({}), model.steps(out.variants)))
    return out


def round_batch(library: Library, trainable: list[Candidate], best: Candidate, now: float, budget_left: float,
                parallel: int) -> list[Candidate]:
    """``best`` and the next best repairs by predicted gain per sample, up to ``parallel`` of them, all within
    ``budget_left`` (each at least its minimum budget). Each retrains another option (two of one option would each
    replace the other) and is either another method for ``best``'s pair (an alternative: the one measured best is
    applied) or independent of every other one (none retrains an option another is trained after, from or against,
    so each stays valid whichever is applied). On one chain every repair made in context depends on the options
    before it, so there the parallel ones are alternatives."""
    batch, cost = [best], needed(library, best)
    for c in sorted(trainable, key=lambda c: (c.success - now) / c.cost, reverse=True):
        if len(batch) == parallel:
            break
        fits = cost + needed(library, c) <= budget_left
        if fits and c.retrained not in {b.retrained for b in batch} and (
                c.position == best.position or all(independent(c, b) for b in batch)):
            batch.append(c)
            cost += needed(library, c)
    return batch


def touched(c: Candidate) -> set[str]:
    """The options a repair is trained from, after or against."""
    return {c.pair.upstream, c.pair.downstream, *(o for o, _ in c.context or ()), *(o for o, _ in c.then or ())}


def independent(a: Candidate, b: Candidate) -> bool:
    return a.retrained not in touched(b) and b.retrained not in touched(a)


def needed(library: Library, c: Candidate) -> float:
    """Its estimated cost, and at least the budget its training can converge in."""
    return max(c.cost, minimum_budget(library.domain, c.retrained))


def budget_shares(library: Library, batch: list[Candidate], budget_left: int) -> list[int]:
    """What is left of the budget, shared in proportion to the estimated costs, each share at least its minimum."""
    if len(batch) == 1:  # the best alone may use everything left, as without workers
        return [budget_left]
    floors = [minimum_budget(library.domain, c.retrained) for c in batch]
    total, spare = sum(c.cost for c in batch), budget_left - sum(floors)
    return [floor + int(spare * c.cost / total) for floor, c in zip(floors, batch)]


def measured_choice(model: PlanModel, variants: dict[str, str], reasons: list[str]) -> dict[str, str]:
    """``variants``, the predicted choice, unless the zoo measured it as a whole plan (:mod:`.plans`) and measured
    another plan it could run higher: a measured plan beats a predicted one only against a measured one."""
    ledger = PlanLedger(model.library)
    chosen = ledger.lookup(model.options, variants)
    if chosen is None:
        return variants
    # every plan still the zoo's counts, also one running an entry made in another plan's context (a place
    # fine-tuned after the zoo's lift, run after a fine-tuned lift): it was measured as it runs. Not one running a
    # partial entry
    runnable = [(v, plan) for v, plan in ledger.measured(model.options) if not ledger.runs_partial(v)]
    best, plan = max(runnable, key=lambda vp: vp[1]["measured"]["rate"])
    if plan["measured"]["rate"] <= chosen["measured"]["rate"]:
        return variants
    changed = ", ".join(f"{o} = {best.get(o) or 'its own'}" for o in model.options if best.get(o) != variants.get(o))
    reasons.append(f"measured as whole plans ({ledger.path.name}): {measured_text(plan['measured'])} with {changed}, "
                   f"against {measured_text(chosen['measured'])} for the predicted choice; runs the measured one")
    return best


def measured_text(measured: dict) -> str:
    return f"{measured['rate']:.1%} [{measured['low']:.1%}, {measured['high']:.1%}] n={measured['n']}"


def _stop_reason(model: PlanModel, variants: dict[str, str], now: float, target: float, budget: int, spent: int,
                 train: bool, seed: int, out: Repair) -> str:
    """Why the repair stops short of ``target``; without ``train`` and with nothing in the zoo to use, the command of
    the next repair to train also goes into ``out.missing``."""
    said = f"predicted task success {now:.1%}, below the target {target:.0%}"
    if target > model.ceiling():
        said += f" (above the {model.ceiling():.1%} these options reach at their own success)"
    nxt = max((c for c in candidates(model, variants, 10**12, True) if not c.cached and c.success >= now + MIN_GAIN),
              key=lambda c: (c.success - now) / c.cost, default=None)
    if nxt is None:
        return f"{said}: no repair in the zoo or to train raises it"
    if train:
        return f"{said}: the next repair ({describe_candidate(nxt, now)}) needs more than the {budget - spent} samples left of --budget {budget}"
    # twice the estimate: a warm start's share is a guess until the zoo has measured one
    command = nxt.adapter.command(model.library, nxt.pair.upstream, nxt.pair.downstream,
                                  max(int(2 * nxt.cost), MIN_SUGGESTED_BUDGET), seed, nxt.upstream_variant, nxt.context,
                                  nxt.then, nxt.downstream_variant)
    if not variants:
        out.missing.append(command)
    return f"{said}: the zoo has no more repairs that raise it; the next to train is `{command}` ({describe_candidate(nxt, now)})"
