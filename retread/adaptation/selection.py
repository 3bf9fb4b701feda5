"""Repair a plan: choose and apply an adapter for every pair judged not composable.

``method="auto"`` picks, per pair, the adapter with the best predicted gain per
training sample. The gain is what the oracle says the pair would reach once
composable (the product of the two options' own success rates) minus what it
predicts now; the cost is the sample count the zoo has measured for that method
on that pair (cached adaptations), else the samples the retrained option needed
to converge independently (its manifest), scaled down for warm starts.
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


def estimated_cost(library: Library, adapter: Adapter, pair: PairPrediction, upstream_variant: str | None) -> tuple[float, str]:
    cached = library.entry_path(adapter.retrained(pair.upstream, pair.downstream), adapter.variant(pair.upstream, pair.downstream, upstream_variant))
    if (cached / "manifest.json").exists():
        return 0.0, "already adapted (cached)"
    retrained = library.entry(adapter.retrained(pair.upstream, pair.downstream)).manifest
    samples = retrained.get("samples_to_convergence") or retrained["steps"]
    if adapter.name == "origin-finetune":
        return WARM_START_COST * samples, f"~{WARM_START_COST:.0%} of {samples} (warm start)"
    return float(samples), f"~{samples} (independent training of {adapter.retrained(pair.upstream, pair.downstream)})"


def choose_adapter(library: Library, pair: PairPrediction, upstream_variant: str | None) -> tuple[Adapter, str]:
    """The adapter with the highest predicted gain per sample, and a sentence saying why."""
    up, down = library.record(pair.upstream, upstream_variant), library.record(pair.downstream)
    target = up.own_success() * down.own_success()
    gain = max(0.0, target - pair.predicted_success)
    best, best_score, why = None, -1.0, ""
    for adapter in ADAPTERS.values():
        if upstream_variant is not None and adapter.retrains == "upstream":
            continue  # cannot retrain an upstream that is itself an adaptation of another pair
        cost, cost_why = estimated_cost(library, adapter, pair, upstream_variant)
        score = float("inf") if cost == 0 else gain / cost
        if score > best_score:
            best, best_score = adapter, score
            why = (f"{adapter.name}: predicted gain {gain:.0%} ({pair.predicted_success:.0%} -> {target:.0%}) "
                   f"for {cost_why} samples")
    return best, why


def repair(library: Library, pairs: list[PairPrediction], method: str, budget: int, *, seed: int = 0,
           measure_episodes: int = 100, log=print) -> Repair:
    """Adapt, left to right, each pair the oracle calls not composable."""
    choose("method", method, METHODS)
    out = Repair()
    if method == "none":
        return out
    for pair in pairs:
        if pair.verdict == "composable":
            continue
        upstream_variant = out.variants.get(pair.upstream)
        if method == "auto":
            adapter, why = choose_adapter(library, pair, upstream_variant)
        else:
            adapter, why = get_adapter(method), f"{method}: chosen by the caller"
        if upstream_variant is not None and adapter.retrains == "upstream":
            # the upstream was already replaced by the previous pair's repair; retraining it again would undo that
            out.reasons.append(f"{pair.upstream} → {pair.downstream}: skipped ({pair.upstream} is already adapted)")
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
