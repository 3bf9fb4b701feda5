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

from retread.defaults import DEFAULT_MAX_REPLANS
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
    settle_steps: int = 0  # env steps the scene was left to settle before replanning (:meth:`Domain.settle_action`)
    end_reason: str = ""
    #: indices into ``steps`` of the options launched though predicted to fail, because the plan had nothing else
    against_prediction: list[int] = field(default_factory=list)


#: an option predicted to succeed less often than this from where the plan stands is not launched
MIN_COMPETENCE = 0.05
#: env steps the scene may settle for after a failed option, before the plan is made again (Kinova3: 4 s, in which
#: the hand gets home from anywhere over the table: 26-65 steps measured)
SETTLE_STEPS = 80


class Executor:
    """Runs a task's plan episode by episode; before each option after the first it asks the option's competence model
    (:class:`~retread.composability.oracle.CompetenceModel`) whether it can succeed from the current state. One
    predicted to fail (below ``min_competence``) is not launched blind: it is held back and the plan made again,
    if the plan from here starts with another option. If it starts with the same one, holding it back would only
    end the episode, so it is launched (counted in :attr:`EpisodeReport.against_prediction`): on Kinova3, places
    predicted to succeed 0 % from cups tilted 20-50 degrees in the hand succeed about a quarter of the time.
    The episode ends early where no option can run: the option that just failed at its very start (INIT false, or
    a constraint broken on its first step, as by a tipped cup) is the one the plan from there starts with.
    Before a replan after an option that ran and failed, the domain's :meth:`~retread.domains.base.Domain.settle_action`
    runs for up to ``settle_steps`` steps (Kinova3: with nothing in hand, open it and take it home, where reach was
    trained to start)."""

    def __init__(self, library: Library, task: str, variants: dict[str, str | None] | None = None,
                 max_replans: int = DEFAULT_MAX_REPLANS,
                 min_competence: float = MIN_COMPETENCE, settle_steps: int = SETTLE_STEPS):
        self.library, self.task, self.max_replans, self.min_competence = library, task, max_replans, min_competence
        self.settle_steps = settle_steps
        self.domain = library.domain
        self.variants = variants or {}
        self.first_plan = htn.plan(task, {f: False for f in htn.task_facts(task)})
        # a replan from any state of this task is a suffix of the first plan: these options suffice
        needed = dict.fromkeys(step.option for step in self.first_plan)
        self.policies = {name: library.option(name, self.variants.get(name)).policy for name in needed}
        self.runner = ChainRunner(self.domain, list(self.policies))
        oracle = library.oracle()
        self.competence = {name: oracle.competence(library.record(name, self.variants.get(name))) for name in needed}

    def launch_check(self, option: str) -> str:
        """Why ``option`` is not launched from the simulator's current state ("" if it is).

        Only a prediction of failure holds an option back, not a start outside its recorded ones: Kinova3 lift was
        trained from staged grasps 0.2 mm apart, so every real grasp lies outside them, and lift still succeeds
        from 94 % of them."""
        embedded = self.domain.oracle_embedding(self.domain.layout.view(self.runner.sim.features()[None]))
        predicted = float(self.competence[option].predict(embedded)[0])
        return f"predicted to succeed {predicted:.0%} from here" if predicted < self.min_competence else ""

    def facts(self) -> dict[str, bool]:
        return self.domain.facts(self.runner.sim.features())

    def run_episode(self, seed: int) -> EpisodeReport:
        report = EpisodeReport(seed, False)
        plan, start, step_seed = list(self.first_plan), OwnOrigin(), seed
        while True:
            for step in plan:
                if step.option not in self.policies:
                    raise RetreadError(f"plan step {step} has no trained option; run `retread train {step.option} --domain {self.domain.name}`")
                why = "" if step_seed is not None else self.launch_check(step.option)
                if why and self._plan_from_here_starts_with() != step.option:
                    state = self.runner.sim.get_state()
                    features = self.runner.sim.features()
                    outcome = StepOutcome(step.option, False, "held back: " + why, 0, features, features, state)
                    report.steps.append(outcome)
                    break
                if why:
                    report.against_prediction.append(len(report.steps))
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
            if outcome.steps > 0:  # an option held back, or stopped at its INIT, changed nothing to settle
                self._settle(report)
            try:
                plan = htn.plan(self.task, self.facts())
            except RetreadError:
                report.end_reason = f"{outcome.option}: {outcome.reason}; no plan from the resulting state"
                return report
            if not plan:
                report.success = True
                report.end_reason = "goal"
                return report
            if plan[0].option == outcome.option and outcome.steps <= 1:
                report.end_reason = (f"{outcome.option}: {outcome.reason} at its start, and the plan from here starts "
                                     f"with it again: no option can run from this state; ended early")
                return report

    def _settle(self, report: EpisodeReport) -> None:
        for _ in range(self.settle_steps):
            action = self.domain.settle_action(self.runner.sim.features())
            if action is None:
                return
            self.runner.sim.step(action)
            report.settle_steps += 1

    def _plan_from_here_starts_with(self) -> str | None:
        """The first option of the plan from the simulator's current state (None: no plan, or nothing left to do)."""
        try:
            plan = htn.plan(self.task, self.facts())
        except RetreadError:
            return None
        return plan[0].option if plan else None

    def close(self) -> None:
        self.runner.close()
