"""Repair a plan: choose and apply an adapter for every pair judged not composable.

``method="auto"`` picks, per pair, the adapter with the best predicted gain per
training sample. A converged adaptation already in the zoo costs nothing, and
among those the highest measured pair success wins. Otherwise the gain is what
the oracle says the pair would reach once composable (the product of the two
options' own success rates) minus what it predicts now, and the cost is the
samples the retrained option needed to converge independently (its manifest),
scaled down for warm starts.

A method that retrains the upstream is run in the plan's context: the upstream
learns from where the options before it really leave it. A converged adaptation
made in a shorter tail of that context (the options just before the upstream,
rolled out from the first of them) counts as in context, and the reason says
so; one made without any context is still reused while the upstream is
not already adapted, and the reason says so; one made in context wins over it.
When the zoo holds a converged downstream adaptation trained from that retrained
upstream's ends and measured better than the upstream's repair alone, it is used
too, one made in the plan's context before one made without.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from retread.adaptation.adapters import (ADAPTERS, Adaptation, Adapter, Context, context_path, context_suffixes, final,
                                         get_adapter)
from retread.adaptation.library import Library
from retread.composability.oracle import PairPrediction
from retread.errors import choose
from retread.skills.zoo import ZooEntry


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


def estimated_cost(library: Library, adapter: Adapter, pair: PairPrediction) -> tuple[float, str]:
    """Samples an adaptation not yet in the zoo is expected to need."""
    retrained = library.entry(adapter.retrained(pair.upstream, pair.downstream)).manifest
    samples = retrained.get("samples_to_convergence") or retrained["steps"]
    if adapter.warm_starts:
        return WARM_START_COST * samples, f"~{WARM_START_COST:.0%} of {samples} (warm start)"
    return float(samples), f"~{samples} (independent training of {adapter.retrained(pair.upstream, pair.downstream)})"


def chain_of(adapter: Adapter, upstream_variant: str | None, context: Context | None):
    """What ``adapter`` chains from in the plan: an adapted upstream (downstream methods) or the context (result methods)."""
    return (None, context) if adapter.retrains == "upstream" else (upstream_variant, None)


def cached_in_plan(library: Library, adapter: Adapter, pair: PairPrediction, upstream_variant: str | None,
                   context: Context | None, budget: int | None) -> tuple[ZooEntry | None, Context | None]:
    """The zoo's final adaptation of this pair for the plan (None: train or resume one), and the context it was
    (or is to be) made in.

    In order: converged in context, the whole context first, then its shorter tails; converged without one, only
    while the upstream is not already adapted (an upstream trained from its own origin would undo the previous
    pair's repair); failed in the whole context within ``budget``."""
    up_variant, chain = chain_of(adapter, upstream_variant, context)
    for tail in context_suffixes(chain):
        entry = adapter.cached(library, pair.upstream, pair.downstream, up_variant, tail)
        if entry is not None and entry.manifest["converged"]:
            return entry, tail
    if chain is not None and upstream_variant is None:
        without = adapter.cached(library, pair.upstream, pair.downstream, up_variant)
        if without is not None and without.manifest["converged"]:
            return without, None
    entry = adapter.cached(library, pair.upstream, pair.downstream, up_variant, chain)
    return (entry if entry is not None and final(entry, budget) else None), chain


def context_note(made_in: Context | None, chain: Context | None) -> str:
    """What a reason adds when an adaptation was made in less than the plan's context ``chain``."""
    if made_in == chain:
        return ""
    if made_in is None:
        return f" (made without the plan's context, {context_path(chain)} before it)"
    return f" (made in part of the plan's context, only {context_path(made_in)} before it)"


def choose_adapter(library: Library, pair: PairPrediction, upstream_variant: str | None,
                   budget: int | None = None, context: Context | None = None) -> tuple[Adapter | None, str]:
    """The adapter with the highest predicted gain per sample, and a sentence saying why.

    Converged adaptations already in the zoo cost nothing more; among them the one with the
    highest measured pair success wins. One that used its budget without converging is tried
    again only with a larger ``budget`` (it resumes). Otherwise: the oracle's predicted gain
    per estimated sample. ``None`` when every adapter has failed within ``budget``. With a
    ``context``, an adaptation made in it beats one made without. A cached result method is
    judged by the pair it makes with the best downstream adaptation chained from it
    (:func:`follow_up` adds that one)."""
    up, down = library.record(pair.upstream, upstream_variant), library.record(pair.downstream)
    target = up.own_success() * down.own_success()
    gain = max(0.0, target - pair.predicted_success)
    best, best_score, why = None, (-1, -1, -1.0), ""
    for adapter in ADAPTERS.values():
        entry, made_in = cached_in_plan(library, adapter, pair, upstream_variant, context, budget)
        chain = chain_of(adapter, upstream_variant, context)[1]
        cached = entry.manifest if entry is not None else None
        if cached is not None and not cached["converged"]:
            continue  # failed within this budget already
        if cached is not None:
            after = cached["after"]["measured"]["rate"]
            reason = (f"{adapter.name}: already adapted in the zoo, measured pair success {after:.0%} after repair"
                      + context_note(made_in, chain))
            chained = chained_fix(library, pair, cached["name"], after, context) if adapter.retrains == "upstream" else None
            if chained is not None:  # judged with the downstream adaptation that follow_up adds after it
                after = chained[1]
                reason += f", {after:.0%} with {chained[0].name} from its ends"
            score = (1, int(made_in is not None or chain is None), after)  # made in (part of) the context first
        else:
            cost, cost_why = estimated_cost(library, adapter, pair)
            score = (0, 0, gain / cost)
            reason = (f"{adapter.name}: predicted gain {gain:.0%} ({pair.predicted_success:.0%} -> {target:.0%}) "
                      f"for {cost_why} samples")
        if score > best_score:
            best, best_score, why = adapter, score, reason
    if best is None:
        why = (f"every adapter already used its budget on {pair.upstream} → {pair.downstream} without converging; "
               "pass a larger --budget to resume them")
    return best, why


def repair(library: Library, pairs: list[PairPrediction], method: str, budget: int, *, seed: int = 0,
           measure_episodes: int = 100, train: bool = True, log=print) -> Repair:
    """Adapt, left to right, each pair the oracle calls not composable.

    With ``train=False`` nothing is trained: an adaptation the zoo cannot supply goes into
    ``missing`` as the command that makes it, and later pairs are named as if it had converged.
    """
    choose("method", method, method_names())
    out = Repair()
    if method == "none":
        return out
    for position, pair in enumerate(pairs):
        if pair.verdict == "composable":
            continue
        upstream_variant = out.variants.get(pair.upstream)
        context = plan_context(pairs, position, out.variants)
        if method == "auto":
            adapter, why = choose_adapter(library, pair, upstream_variant, budget, context)
            if adapter is None:
                out.reasons.append(f"{pair.upstream} → {pair.downstream}: {why}; kept the independent options")
                continue
        else:
            adapter, why = get_adapter(method), f"{method}: chosen by the caller"
        up_variant, chain = chain_of(adapter, upstream_variant, context)
        # an upstream retrained from the context's ends supersedes an earlier adaptation of it: it starts there too
        entry, made_in = cached_in_plan(library, adapter, pair, upstream_variant, context, budget)
        if entry is not None and made_in != chain:
            if method != "auto":  # auto's reason says so already
                why += context_note(made_in, chain)
            chain = made_in  # reuse the zoo's converged adaptation made in less of the context rather than train another
        if not train and adapter.reusable(library, pair.upstream, pair.downstream, up_variant, budget, chain) is None:
            out.missing.append(adapter.command(library, pair.upstream, pair.downstream, budget, seed, up_variant, chain))
            out.variants[adapter.retrained(pair.upstream, pair.downstream)] = adapter.variant(
                pair.upstream, pair.downstream, up_variant, chain)
            continue
        adaptation = adapter.adapt(library, pair.upstream, pair.downstream, budget, seed=seed, upstream_variant=up_variant,
                                   context=chain, measure_episodes=measure_episodes, log=log)
        out.adaptations.append(adaptation)
        if adaptation.converged:
            out.variants[adaptation.retrained] = adaptation.variant
            out.reasons.append(f"{pair.upstream} → {pair.downstream}: {why}")
            if method == "auto" and adapter.retrains == "upstream":
                follow_up(library, pair, adaptation, out, budget, seed, measure_episodes, log, context)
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


def chained_fix(library: Library, pair: PairPrediction, upstream_variant: str, better_than: float,
                context: Context | None = None) -> tuple[Adapter, float, Context | None] | None:
    """The converged downstream adaptation in the zoo chained from the retrained upstream ``upstream_variant``,
    measured better than ``better_than``: its adapter, measured pair success and the context it was made in; None if
    there is none. One made in the plan's ``context`` (or a tail of it) wins over one made without, then the highest
    measured success.

    Only one made from that upstream's current policy counts (:meth:`Adapter.cached` checks the parents' hashes):
    once the upstream is retrained, the downstream trained from its old ends is not reused."""
    best, best_score = None, None
    for adapter in ADAPTERS.values():
        if adapter.retrains != "downstream":
            continue
        for made_in in [*context_suffixes(context), None]:
            entry = adapter.cached(library, pair.upstream, pair.downstream, upstream_variant, made_in)
            if entry is None or not entry.manifest["converged"]:
                continue
            rate = entry.manifest["after"]["measured"]["rate"]
            score = (made_in is not None, rate)
            if rate > better_than and (best_score is None or score > best_score):
                best, best_score = (adapter, rate, made_in), score
            break  # the longest context it was made in is the one that counts
    return best


def follow_up(library: Library, pair: PairPrediction, upstream_fix: Adaptation, out: Repair, budget: int, seed: int,
              measure_episodes: int, log, context: Context | None = None) -> None:
    """``auto`` only: reuse a converged downstream adaptation chained from the retrained upstream, if the zoo
    measured it better. (A method named by the caller is that method alone.)

    A result method can leave the pair short of composable (an upstream retrained against the competence model
    ends where the model is wrong); a downstream adaptation trained from the new upstream's ends then finishes
    the repair. Only from the zoo: nothing is trained for it.
    """
    measured = upstream_fix.after.get("measured") or {}
    if not measured.get("n"):
        return  # the upstream's repair was not measured: nothing to compare the chained pair with
    alone = measured["rate"]
    chained = chained_fix(library, pair, upstream_fix.variant, alone, context)
    if chained is None:
        return
    adapter, rate, made_in = chained
    adaptation = adapter.adapt(library, pair.upstream, pair.downstream, budget, seed=seed, upstream_variant=upstream_fix.variant,
                               context=made_in, measure_episodes=measure_episodes, log=log)
    out.adaptations.append(adaptation)
    out.variants[adaptation.retrained] = adaptation.variant
    out.reasons.append(f"{pair.upstream} → {pair.downstream}: then {adapter.name} from the adapted {pair.upstream}, already in "
                       f"the zoo: measured pair success {rate:.0%} against {alone:.0%} with {upstream_fix.method} alone")
