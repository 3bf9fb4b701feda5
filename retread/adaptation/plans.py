"""Whole plans measured in the simulator: evidence the plan-level repair weighs above its prediction.

The chooser (:func:`~retread.adaptation.selection.repair_plan`) predicts a plan's success as a product of its
steps' conditional successes, each from a pair measured on its own or the oracle. Where a chain shifts what each
option hands on (a crooked grasp tips the cup at place), the product over-estimates: on Kinova3 it predicted
86 % for the repaired plan that measured 53 %. A plan measured as a whole, first pass from the task's start,
settles the choice between plans that both were: ``retread measure-plan`` records one in the zoo
(``plans.json``), keyed by the options it runs and the hashes of their policies, so that a retrained option
voids it.

A partial entry (one that missed its adapter's bar within its budget) is never run, unless the plan is the unit
that accepts it: ``retread measure-plan --accept`` moves a measured plan's partial entries to ``adapted/`` when that
plan is clearly better than every plan the chooser may run (:func:`clearly_better`). Kinova3's place held to 96.8 %
in its context and carry to 90 % of live runs both missed their bars; the plan running them measured 86.0 %
against 78.5 % for the best plan the chooser could run, on the same seeds.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from scipy.stats import binomtest

from retread.adaptation.adapters import trained_start
from retread.adaptation.library import Library
from retread.domains.chain import measure_chain
from retread.errors import RetreadError
from retread.skills.io import write_json_atomic
from retread.skills.zoo import adapted_dir
from retread.stats import rate_with_interval

LEDGER = "plans.json"
CLEARLY_BETTER_P = 0.025  # one-sided: a plan accepts its partial entries only past this level of evidence


def plan_key(options: list[str], variants: dict[str, str]) -> list[list]:
    """The plan as ``[[option, variant or None], ...]``, in order."""
    return [[option, variants.get(option)] for option in options]


def plan_hashes(library: Library, options: list[str], variants: dict[str, str]) -> list[str]:
    return [library.entry(option, variants.get(option)).manifest["files"]["model.zip"] for option in options]


class PlanLedger:
    """The zoo's measured plans (``<zoo>/plans.json``); a measurement counts only while its policies are the zoo's."""

    def __init__(self, library: Library):
        self.library = library
        self.path = Path(library.root) / LEDGER

    def plans(self) -> list[dict]:
        """Every recorded measurement, current or not."""
        if not self.path.exists():
            return []
        try:
            return json.loads(self.path.read_text())["plans"]
        except (json.JSONDecodeError, KeyError, TypeError) as e:
            raise RetreadError(f"{self.path} is not a plan ledger ({e}); restore it from git or delete it to measure "
                               "plans again") from None

    def _current(self, plan: dict) -> bool:
        """Whether every policy the measured ``plan`` ran is still the zoo's."""
        if not all(self.library.has(option, variant) for option, variant in plan["plan"]):
            return False
        options, variants = [o for o, _ in plan["plan"]], {o: v for o, v in plan["plan"] if v is not None}
        return plan["parents"] == plan_hashes(self.library, options, variants)

    def runs_partial(self, variants: dict[str, str]) -> bool:
        """Whether a plan with these variants runs a partial entry that no plan accepted: kept for its measurements,
        never run as converged, and not package data, so such a plan is measured but never chosen."""
        return not all(usable(self.library.entry(option, variant).manifest) for option, variant in variants.items())

    def measured(self, options: list[str]) -> list[tuple[dict[str, str], dict]]:
        """(variants, measured) of every plan running ``options`` whose policies are still the zoo's."""
        return [({o: v for o, v in plan["plan"] if v is not None}, plan) for plan in self.plans()
                if [o for o, _ in plan["plan"]] == list(options) and self._current(plan)]

    def lookup(self, options: list[str], variants: dict[str, str]) -> dict | None:
        """The measurement of this plan with these variants, if its policies are still the zoo's."""
        key = plan_key(options, variants)
        return next((plan for plan in self.plans() if plan["plan"] == key and self._current(plan)), None)

    def accept(self, options: list[str], variants: dict[str, str], log=print) -> list[str]:
        """Accept the partial entries of the measured plan ``variants`` if it is clearly better than the best measured
        plan the chooser may run: each moves to ``adapted/`` (package data, and run by ``auto``), its manifest saying
        which plan accepted it against which. Returns the accepted entries' names."""
        plan = self.lookup(options, variants)
        if plan is None:
            raise RetreadError("this plan has not been measured with the zoo's policies; measure it first "
                               "(`retread measure-plan --variants ...`)")
        partial = {o: v for o, v in variants.items() if not usable(self.library.entry(o, v).manifest)}
        if not partial:
            return []
        rivals = [p for v, p in self.measured(options) if not self.runs_partial(v)]
        if not rivals:
            raise RetreadError("no plan the chooser may run has been measured, so nothing says this one is better: "
                               "measure the auto plan first (`retread measure-plan` with its --variants, same --seed)")
        best = max(rivals, key=lambda p: p["measured"]["rate"])
        if not clearly_better(plan, best):
            log(f"not accepted: {plan['measured']['rate']:.1%} is not clearly above {best['measured']['rate']:.1%} "
                f"(`{best['command']}`)")
            return []
        for option, variant in partial.items():
            entry = self.library.entry(option, variant)
            write_json_atomic(entry.path / "manifest.json", entry.manifest | {"accepted": {
                "plan": plan["plan"], "measured": measured_rate(plan), "against": best["plan"],
                "against_measured": measured_rate(best), "command": plan["command"]}})
            os.replace(entry.path, adapted_dir(self.library.root, variant, converged=True))
            log(f"accepted {option} = {entry.id}: the plan measured {plan['measured']['rate']:.1%} against "
                f"{best['measured']['rate']:.1%} for the best plan the chooser could run")
        return list(partial.values())

    def record(self, options: list[str], variants: dict[str, str], measured: dict, seed: int, command: str) -> dict:
        """Add (or replace) this plan's measurement; saved atomically."""
        key, hashes = plan_key(options, variants), plan_hashes(self.library, options, variants)
        plan = {"plan": key, "parents": hashes, "measured": measured, "seed": seed, "command": command}
        kept = [p for p in self.plans() if p["plan"] != key]
        write_json_atomic(self.path, {"plans": [*kept, plan]})
        return plan


def measure_plan(library: Library, options: list[str], variants: dict[str, str], episodes: int, seed: int) -> dict:
    """First-pass success of the plan over ``episodes`` runs (episode e seeded ``seed + e``), no replanning, with each
    run's outcome (``outcomes``, "1" or "0" per run); the first option starts where the plan starts it (its own
    origin, or for an adapted entry the states it was trained from), so two plans measured from the same seed
    start every run alike."""
    if episodes <= 0:
        raise RetreadError(f"--episodes {episodes}: a plan is measured over at least one run, e.g. --episodes 200")
    chain = [(option, library.option(option, variants.get(option)).policy) for option in options]
    first = variants.get(options[0])
    start = trained_start(library.record(options[0], first), first)
    success = [c.success for c in measure_chain(library.domain, chain, episodes, seed, start)]
    return rate_with_interval(success) | {"outcomes": "".join("1" if s else "0" for s in success)}


def usable(manifest: dict) -> bool:
    """Whether the chooser may run an entry: it converged, or a measured plan accepted it (:meth:`PlanLedger.accept`)."""
    return bool(manifest["converged"] or manifest.get("accepted"))


def measured_rate(plan: dict) -> dict:
    return {k: plan["measured"][k] for k in ("rate", "low", "high", "n")}


def clearly_better(plan: dict, other: dict) -> bool:
    """Whether the measured ``plan`` beats ``other``. Measured from the same seeds, run for run: a one-sided sign test
    on the runs where one succeeded and the other did not (p < CLEARLY_BETTER_P); otherwise ``plan``'s 95 % interval
    lies above ``other``'s rate."""
    mine, theirs = plan["measured"].get("outcomes"), other["measured"].get("outcomes")
    if mine and theirs and len(mine) == len(theirs) and plan["seed"] == other["seed"]:
        wins = sum(a == "1" and b == "0" for a, b in zip(mine, theirs))
        losses = sum(a == "0" and b == "1" for a, b in zip(mine, theirs))
        return wins > losses and binomtest(wins, wins + losses, 0.5, alternative="greater").pvalue < CLEARLY_BETTER_P
    return plan["measured"]["low"] > other["measured"]["rate"]
