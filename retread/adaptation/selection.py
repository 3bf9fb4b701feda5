"""Repair a plan: choose and apply an adapter for every pair judged not composable.

``method="auto"`` picks, per pair, the adapter with the best predicted gain per
training sample. A converged adaptation already in the zoo costs nothing, and
among those the highest measured pair success wins. Otherwise the gain is what
the oracle says the pair would reach once composable (the product of the two
options' own success rates) minus what it predicts now, and the cost is the
samples the retrained option needed to converge independently (its manifest),
scaled down for warm starts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from retread.adaptation.adapters import ADAPTERS, Adaptation, Adapter, get_adapter
from retread.adaptation.library import Library
from retread.composability.oracle import PairPrediction
from retread.errors import choose

METHODS = ("none", "auto", *ADAPTERS)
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


def choose_adapter(library: Library, pair: PairPrediction, upstream_variant: str | None,
                   budget: int | None = None) -> tuple[Adapter | None, str]:
    """The adapter with the highest predicted gain per sample, and a sentence saying why.

    Converged adaptations already in the zoo cost nothing more; among them the one with the
    highest measured pair success wins. One that used its budget without converging is tried
    again only with a larger ``budget`` (it resumes). Otherwise: the oracle's predicted gain
    per estimated sample. ``None`` when every adapter has failed within ``budget``."""
    up, down = library.record(pair.upstream, upstream_variant), library.record(pair.downstream)
    target = up.own_success() * down.own_success()
    gain = max(0.0, target - pair.predicted_success)
    best, best_score, why = None, (-1, -1.0), ""
    for adapter in ADAPTERS.values():
        if upstream_variant is not None and adapter.retrains == "upstream":
            continue  # cannot retrain an upstream that is itself an adaptation of another pair
        entry = adapter.cached(library, pair.upstream, pair.downstream, upstream_variant)
        cached = entry.manifest if entry is not None else None
        if cached is not None and not cached["converged"]:
            if budget is None or budget <= cached["budget"]:
                continue  # failed within this budget already
            cached = None  # a larger budget resumes it
        if cached is not None:
            after = cached["after"]["measured"]["rate"]
            score = (1, after)
            reason = f"{adapter.name}: already adapted in the zoo, measured pair success {after:.0%} after repair"
        else:
            cost, cost_why = estimated_cost(library, adapter, pair)
            score = (0, gain / cost)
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
    choose("method", method, METHODS)
    out = Repair()
    if method == "none":
        return out
    for pair in pairs:
        if pair.verdict == "composable":
            continue
        upstream_variant = out.variants.get(pair.upstream)
        if method == "auto":
            adapter, why = choose_adapter(library, pair, upstream_variant, budget)
            if adapter is None:
                out.reasons.append(f"{pair.upstream} → {pair.downstream}: {why}; kept the independent options")
                continue
        else:
            adapter, why = get_adapter(method), f"{method}: chosen by the caller"
        if upstream_variant is not None and adapter.retrains == "upstream":
            # the upstream was already replaced by the previous pair's repair; retraining it again would undo that
            out.reasons.append(f"{pair.upstream} → {pair.downstream}: skipped ({pair.upstream} is already adapted)")
            continue
        if not train and adapter.reusable(library, pair.upstream, pair.downstream, upstream_variant, budget) is None:
            out.missing.append(adapter.command(library, pair.upstream, pair.downstream, budget, seed, upstream_variant))
            out.variants[adapter.retrained(pair.upstream, pair.downstream)] = adapter.variant(pair.upstream, pair.downstream, upstream_variant)
            continue
        adaptation = adapter.adapt(library, pair.upstream, pair.downstream, budget, seed=seed,
                                   upstream_variant=upstream_variant, measure_episodes=measure_episodes, log=log)
        out.adaptations.append(adaptation)
        if adaptation.converged:
            out.variants[adaptation.retrained] = adaptation.variant
            out.reasons.append(f"{pair.upstream} → {pair.downstream}: {why}")
        else:
            out.reasons.append(f"{pair.upstream} → {pair.downstream}: {adapter.name} did not converge in {budget} steps; "
                               "kept the independent option")
    return out
