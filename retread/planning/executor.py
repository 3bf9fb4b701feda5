"""Execute a task in the simulator: plan, run options, check, replan.

Lazy-lookahead acting, our own loop over GTPyhop's planner: plan from the
symbolic state abstracted from the simulator, run the plan's options one after
another (each checks INIT, then runs to TERM, a maintenance violation, an
environment constraint or its horizon), and when one fails re-abstract the
state and plan again, at most ``max_replans`` times. The episode succeeds only
if the task's goal holds in the simulator at the end.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from retread.domains.base import Continue, OwnOrigin
from retread.domains.chain import ChainRunner, StepOutcome
from retread.errors import RetreadError
from retread.planning import htn
from retread.adaptation.library import Library


@dataclass
class EpisodeReport:
    seed: int
    success: bool
    steps: list[StepOutcome] = field(default_factory=list)
    replans: int = 0
    end_reason: str = ""


class Executor:
    def __init__(self, library: Library, task: str, variants: dict[str, str | None] | None = None, max_replans: int = 2):
        self.library, self.task, self.max_replans = library, task, max_replans
        self.domain = library.domain
        self.variants = variants or {}
        self.first_plan = htn.plan(task, {f: False for f in htn.task_facts(task)})
        # a replan from any state of this task is a suffix of the first plan: these options suffice
        needed = dict.fromkeys(step.option for step in self.first_plan)
        self.policies = {name: library.option(name, self.variants.get(name)).policy for name in needed}
        self.runner = ChainRunner(self.domain, list(self.policies))

    def facts(self) -> dict[str, bool]:
        return self.domain.facts(self.runner.sim.features())

    def run_episode(self, seed: int) -> EpisodeReport:
        report = EpisodeReport(seed, False)
        plan, start, step_seed = list(self.first_plan), OwnOrigin(), seed
        while True:
            for step in plan:
                if step.option not in self.policies:
                    raise RetreadError(f"plan step {step} has no trained option; run `retread train {step.option} --domain {self.domain.name}`")
                outcome = self.runner.run_option(step.option, self.policies[step.option], start=start, seed=step_seed)
                start, step_seed = Continue(), None
                report.steps.append(outcome)
                if not outcome.success:
                    break
            else:
                report.success = htn.goal_reached(self.task, self.facts())
                report.end_reason = "goal" if report.success else "goal not reached"
                return report
            if report.replans >= self.max_replans:
                report.end_reason = f"{outcome.option}: {outcome.reason}; replan budget used"
                return report
            report.replans += 1
            try:
                plan = htn.plan(self.task, self.facts())
            except RetreadError:
                report.end_reason = f"{outcome.option}: {outcome.reason}; no plan from the resulting state"
                return report
            if not plan:
                report.success = True
                report.end_reason = "goal"
                return report

    def close(self) -> None:
        self.runner.close()
