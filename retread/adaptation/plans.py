"""Whole plans measured in the simulator: evidence the plan-level repair weighs above its prediction.

The chooser (:func:`~retread.adaptation.selection.repair_plan`) predicts a plan's success as a product of its
steps' conditional successes, each from a pair measured on its own or the oracle. Where a chain shifts what each
option hands on (a crooked grasp tips the cup at place), the product over-estimates: on Kinova3 it predicted
86 % for the repaired plan that measured 53 %. A plan measured as a whole, first pass from the task's start,
settles the choice between plans that both were: ``retread measure-plan`` records one in the zoo
(``plans.json``), keyed by the options it runs and the hashes of their policies, so that a retrained option
voids it.
"""

from __future__ import annotations

import json
from pathlib import Path

from retread.adaptation.adapters import trained_start
from retread.adaptation.library import Library
from retread.domains.chain import measure_chain
from retread.errors import RetreadError
from retread.skills.io import write_json_atomic
from retread.stats import rate_with_interval

LEDGER = "plans.json"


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
        """Whether a plan with these variants runs a partial entry: kept for its measurements, never run as converged,
        and not package data, so such a plan is measured but never chosen."""
        return not all(self.library.entry(option, variant).manifest["converged"] for option, variant in variants.items())

    def measured(self, options: list[str]) -> list[tuple[dict[str, str], dict]]:
        """(variants, measured) of every plan running ``options`` whose policies are still the zoo's."""
        return [({o: v for o, v in plan["plan"] if v is not None}, plan) for plan in self.plans()
                if [o for o, _ in plan["plan"]] == list(options) and self._current(plan)]

    def lookup(self, options: list[str], variants: dict[str, str]) -> dict | None:
        """The measurement of this plan with these variants, if its policies are still the zoo's."""
        key = plan_key(options, variants)
        return next((plan for plan in self.plans() if plan["plan"] == key and self._current(plan)), None)

    def record(self, options: list[str], variants: dict[str, str], measured: dict, seed: int, command: str) -> dict:
        """Add (or replace) this plan's measurement; saved atomically."""
        key, hashes = plan_key(options, variants), plan_hashes(self.library, options, variants)
        plan = {"plan": key, "parents": hashes, "measured": measured, "seed": seed, "command": command}
        kept = [p for p in self.plans() if p["plan"] != key]
        write_json_atomic(self.path, {"plans": [*kept, plan]})
        return plan


def measure_plan(library: Library, options: list[str], variants: dict[str, str], episodes: int, seed: int) -> dict:
    """First-pass success of the plan over ``episodes`` runs (episode e seeded ``seed + e``), no replanning; the first
    option starts where the plan starts it (its own origin, or for an adapted entry the states it was trained from)."""
    if episodes <= 0:
        raise RetreadError(f"--episodes {episodes}: a plan is measured over at least one run, e.g. --episodes 200")
    chain = [(option, library.option(option, variants.get(option)).policy) for option in options]
    first = variants.get(options[0])
    start = trained_start(library.record(options[0], first), first)
    return rate_with_interval([c.success for c in measure_chain(library.domain, chain, episodes, seed, start)])
