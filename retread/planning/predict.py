"""Predict-only mode: plan a task and predict its success from the shipped sets.

Constructs no simulator and executes nothing: the plan comes from GTPyhop, the
numbers from the composability oracle over the zoo's origin/result/episode sets.
"""

from __future__ import annotations

from dataclasses import dataclass

from retread.composability.oracle import Oracle, PairPrediction, SequencePrediction
from retread.composability.sets import NothingPractised, mode_of
from retread.defaults import DEFAULT_ESTIMATOR, DEFAULT_THRESHOLD
from retread.planning import htn
from retread.adaptation.library import Library
from retread.errors import RetreadError, validated



@dataclass
class TaskPrediction:
    task: str
    domain: str
    plan: list[htn.PlanStep]
    sequence: SequencePrediction
    variants: dict[str, str | None]
    mode: str  # mode_of(records): "a priori", or "practised" when a record kept episodes practised after its upstream

    @property
    def pairs(self) -> list[PairPrediction]:
        return self.sequence.pairs

    def to_dict(self) -> dict:
        return {
            "task": self.task,
            "domain": self.domain,
            "plan": [str(s) for s in self.plan],
            "variants": self.variants,
            "mode": self.mode,
            **self.sequence.to_dict(),
        }


def initial_facts(task: str) -> dict[str, bool]:
    """The symbolic state a task starts from: nothing achieved yet."""
    return {fact: False for fact in htn.task_facts(task)}


def make_oracle(library: Library, *, estimator: str = DEFAULT_ESTIMATOR, threshold: float = DEFAULT_THRESHOLD,
                seed: int = 0) -> Oracle:
    return library.oracle(estimator=estimator, threshold=threshold, seed=seed)


@validated
def predict(
    task: str,
    domain: str | None = None,
    *,
    estimator: str = DEFAULT_ESTIMATOR,
    threshold: float = DEFAULT_THRESHOLD,
    seed: int = 0,
    variants: dict[str, str | None] | None = None,
    practised: bool = False,
) -> TaskPrediction:
    """Plan ``task`` and predict every pair and the whole sequence, without executing anything.

    ``variants`` maps an option name to an adapted zoo entry to use instead of
    the independent one. ``domain`` defaults to the task's own (``open_door``: ``kinova3-door``). ``practised``: an
    option's competence data keeps the episodes it ran from the recorded ends of the option before it (``retread
    probe OPTION --practised-from UPSTREAM``), so the prediction is labelled ``practised``, no longer a priori.
    """
    if variants is not None and not isinstance(variants, dict):
        raise RetreadError(f"variants must map option names to adapted zoo entries, got {variants!r}")
    plan = htn.plan(task, initial_facts(task))
    library = Library.of(htn.task_domain(task, domain), practised=practised)
    oracle = make_oracle(library, estimator=estimator, threshold=threshold, seed=seed)  # bad input fails first
    variants = {step.option: (variants or {}).get(step.option) for step in plan}
    records = library.records([step.option for step in plan], variants)
    if practised and mode_of(records) != "practised":
        raise NothingPractised()
    return TaskPrediction(task, library.domain.name, plan, oracle.sequence(records), variants, mode_of(records))
