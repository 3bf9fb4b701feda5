"""Adapters: make a connected-but-not-composable pair (o_i, o_j) composable.

``adapter.adapt(upstream, downstream, budget)`` retrains one of the two:

- ``origin``          (paper) new o_j trained from states where o_i really ends (R_i): O'_j >= R_i; on every pair
                            of a plan, composable or not, left to right: the new o_j ends in a new R'_j
- ``origin-finetune`` (ours)  o_j warm-started, trained from a mix of R_i and its own origin
- ``chain-finetune``  (ours)  origin-finetune in the plan's context, every pair, held to a 98 % bar judged on
                            held-out starts where the plan really starts o_j; a violation costs it what a
                            success earns (the plan ends there)
- ``rm-centroid``     (paper) new o_i trained to end at the O_j sample nearest O_j's centroid
- ``rm-median``       (paper abstract) ... at the medoid of O_j
- ``rm-density``      (paper) ... at the O_j sample with the most neighbours
- ``rm-support``      (ours)  new o_i trained to end anywhere o_j's competence model predicts success
- ``rm-support-finetune`` (ours) the same, warm-started from o_i's own policy
- ``rm-suffix-finetune`` (ours) o_i warm-started, still stopped at its TERM, paid there in proportion to how often
                            the rest of the plan (o_j and the options after it, ``then``) succeeds from where it
                            ends, as rollouts of the plan measure it (F_k, :mod:`feasibility`)
- ``rm-suffix-refit`` (ours)  the same, with F_k refitted on live runs of the plan at every evaluation, which
                            also judge it (T-STAR's alternation)

The adapted option is stored in the zoo like an independent one, with a
manifest naming method, pair, budget, samples and parent hashes; asking again
for the same adaptation returns the cached one.

Sequence context: given the options that run before the upstream in the plan
(``context``), an adapter trains from where the plan really leaves them, not
from the upstream's own origin set, and measures the pair from there. A result
method retrains the upstream from the context's real ends; a downstream method
trains from where the upstream really ends when it starts there. In a chain the
upstream starts from those states, and options trained from their own origin
can end differently there (Kinova3: lift hands carry a tilted cup; carry keeps
the tilt; place tips it). A one-option context uses that option's recorded
result set; a longer one (or a downstream method's) is rolled out from the first
option's origin, and the states are kept with the run so that it resumes on them.
"""

from __future__ import annotations

import shutil
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from retread.adaptation.goals import GOALS
from retread.adaptation.library import Library
from retread.adaptation.tasks import GoalPoseTask, SuffixBonusTask, SupportTask
from retread.composability.feasibility import SuffixFeasibility
from retread.composability.oracle import Oracle
from retread.composability.sets import OptionRecord
from retread.defaults import DEFAULT_MEASURE_EPISODES, DEFAULT_TARGET
from retread.domains.base import Mixture, OwnOrigin, StatePool
from retread.domains.chain import chain_end_states, measure_chain, suffix_samples
from retread.domains.training import adaptation_run_dir, option_config, option_job, warm_start_model
from retread.errors import RetreadError, choose, validated
from retread.registrations import remember
from retread.skills.features import FeatureView
from retread.skills.io import exclusive_dir, write_json_atomic, write_npz_atomic
from retread.skills.option import TERM_BONUS
from retread.skills.training import Judge, TrainingJob, TrainResult, has_checkpoint, train
from retread.skills.zoo import ZooEntry, adapted_dir, publish, read_entry, short_id
from retread.stats import rate_with_interval, wilson_interval


@dataclass
class Adaptation:
    method: str
    upstream: str
    downstream: str
    retrained: str  # which option of the pair was retrained
    variant: str  # zoo name of the adapted option
    samples: int  # env steps spent training it
    converged: bool
    curve: list
    before: dict  # {"predicted": float, "measured": {rate, low, high, n}}
    after: dict
    entry: ZooEntry
    cached: bool = False
    note: str = ""
    upstream_variant: str | None = None  # the adapted upstream this pair chains from, if any
    context: "Context | None" = None  # the options run before the upstream, as (option, variant)
    then: "Context | None" = None  # the options run after the downstream (methods that plan ahead)
    downstream_variant: str | None = None  # the adapted downstream it was made from, if any (uses_downstream_variant)

    def pair_options(self) -> tuple[tuple[str, str | None], tuple[str, str | None]]:
        """The repaired pair as (option, zoo variant) for upstream and downstream, as :func:`measure_pair` takes it."""
        return pair_options(self.upstream, self.downstream, self.upstream_variant, self.retrained, self.variant,
                            self.downstream_variant)

    def to_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "entry"} | {"path": str(self.entry.path)}


def pair_options(upstream: str, downstream: str, upstream_variant: str | None = None,
                 retrained: str | None = None, variant: str | None = None, downstream_variant: str | None = None):
    """(option, variant) of both sides of a pair, with ``variant`` in place of whichever side was ``retrained``."""
    up_variant = variant if retrained == upstream else upstream_variant
    down_variant = variant if retrained == downstream else downstream_variant
    return (upstream, up_variant), (downstream, down_variant)


# The options that run before the upstream in the plan, first to last, each with its adapted variant (None: the zoo's own).
Context = tuple[tuple[str, "str | None"], ...]
# A start the downstream (or the rest of the plan) succeeds from at least this often is one to end in (result methods).
SUPPORTED = 0.9
# Suffix method: its bar is the F_k of the best this share of where the upstream now ends (at most SUPPORTED), and
# F_k must be at least SUFFIX_GAIN higher there than the plan's rate, else ending elsewhere would not help.
BEST_SHARE = 0.25
SUFFIX_GAIN = 0.05
# Chain rollouts that give a context's states: enough distinct starts to train from (Kinova3, reach → grasp →
# lift → carry: 2 min, 234 carry ends). Kept with the run, not in the cache key: a change affects new runs only.
CONTEXT_ROLLOUTS = 300
# chain-finetune's bar, in the chain: five steps at 90 % give a 59 % task, a 90 % task needs ~98 % at each step
CHAIN_SUCCESS = 0.98
# share of the plan's starts chain-finetune never trains from and judges its bar on: judged on the starts it trained
# from, the Kinova3 grasp after reach passed 98 % over 200 and then measured 92.5 % after live reaches (95.5 % before)
HELD_OUT = 0.3
# its context rollouts: ~700 starts to train from and ~300 held out, so the 200-episode confirmation redraws few
CHAIN_ROLLOUTS = 1000
# rm-suffix-refit: live runs of the plan an evaluation judges by and refits F_k on (a confirmation runs more)
REFIT_ROLLOUTS = 60
REFITS_FILE = "suffix_refits.npz"
# ... and its bar: the task's target over how often the plan reaches the upstream (a 90 % task whose first options
# get 96 % of runs to grasp needs grasp and the rest at 94 %), at least SUPPORTED, at most REFIT_MAX_BAR
REFIT_MAX_BAR = 0.98


def context_names(context: Context) -> list[str]:
    return [variant or option for option, variant in context]


def context_label(context: Context) -> str:
    """In zoo names: ``lift``, ``reach-grasp-lift``."""
    return "-".join(context_names(context))


def context_path(context: Context) -> str:
    """In messages: ``reach → grasp-rm-suffix-refit-9496da → lift`` (an adapted entry by its id: names run long)."""
    return " → ".join(short_id(name) for name in context_names(context))


def as_context(value) -> Context | None:
    """A manifest's context as a :data:`Context`; entries made before longer contexts store one ``[option, variant]``."""
    if not value:
        return None
    return tuple((option, variant) for option, variant in ([value] if isinstance(value[0], str) else value))


def parse_context(library: Library, names: str, flag: str = "--after") -> Context:
    """``lift`` -> (("lift", None),); ``reach,grasp,lift__origin__grasp-lift`` -> the three, the last an adapted entry,
    which may be given by its id instead: the context holds its long name, so names built from it do not depend on
    which the user typed."""
    context = []
    for name in (n.strip() for n in names.split(",")):
        options = library.domain.option_names
        if name not in options and "__" not in name and name.split("-", 1)[0] not in options:
            library.entry(name)  # not an option, nor an entry's name or id: the error lists the options
        variant = None if name in options else library.variant_name(name)
        option = variant.split("__", 1)[0] if variant else name
        entry = library.entry(option, variant)  # an unknown option or entry: the error names the fix
        if entry.option != option:
            raise RetreadError(f"{flag} {name}: that entry is an adaptation of {entry.option}, not of {option}")
        context.append((option, variant))
    return tuple(context)


def context_suffixes(context: Context | None) -> list[Context]:
    """The context and its shorter tails, longest first: (reach, grasp, lift), (grasp, lift), (lift,)."""
    return [context[i:] for i in range(len(context))] if context else []


@dataclass
class StartPools:
    """Where the plan starts the upstream (None: its own origin) and where the upstream then really ends."""

    upstream_starts: np.ndarray | None
    upstream_ends: np.ndarray


@dataclass
class PairToAdapt:
    """The pair an adapter works on, as :meth:`Adapter.prepare` and :meth:`Adapter.job` receive it: both options'
    records, the plan context run before it and the options ``then`` after it, and what ``prepare`` rolls out."""

    library: Library
    upstream: OptionRecord
    downstream: OptionRecord
    seed: int
    oracle: Oracle = field(repr=False, default=None)
    upstream_variant: str | None = None
    context: Context | None = None
    pools: StartPools | None = None  # set by :meth:`Adapter.prepare` before anything is measured or trained
    then: Context | None = None
    downstream_variant: str | None = None  # the adapted downstream the plan runs (uses_downstream_variant)
    suffix: "SuffixFit | None" = None  # set by a method that plans ahead
    run_dir: Path | None = None  # where the run keeps what it rolls out (set by :meth:`Adapter.prepare`)
    target: float = DEFAULT_TARGET  # the task success the plan is repaired for (rm-suffix-refit's bar follows from it)

    @property
    def domain(self):
        return self.library.domain

    @cached_property
    def context_records(self) -> list[OptionRecord]:
        return [self.library.record(*c) for c in self.context or ()]

    @property
    def upstream_start(self) -> StatePool | None:
        """Where the upstream starts in the plan when a context is given: the context's real ends."""
        starts = self.pools.upstream_starts
        return StatePool(starts) if starts is not None else None

    @property
    def upstream_ends(self) -> StatePool:
        return StatePool(self.pools.upstream_ends)

    def start_pools(self, run_dir: Path, retrains: str, episodes: int, log=print) -> StartPools:
        """The run's start pools: from the recorded sets where they suffice, else read back if this run already rolled
        them out from the same policies (a resume trains on the same states), else rolled out ``episodes`` times
        and saved. A result method needs only where the context leaves the upstream; a downstream method also
        where the upstream then ends."""
        recorded_ends = self.upstream.successful_ends().states
        if self.context is None:
            return StartPools(None, recorded_ends)
        if retrains == "upstream" and len(self.context) == 1:
            return StartPools(self.context_records[0].successful_ends().states, recorded_ends)
        chain = [*self.context, *([(self.upstream.name, self.upstream_variant)] if retrains == "downstream" else [])]
        made_from = self.made_from(chain)
        file = run_dir / "start_pools.npz"
        saved = saved_rollouts(file, made_from, log)
        if saved is not None:
            return StartPools(saved["upstream_starts"], saved["upstream_ends"] if retrains == "downstream" else recorded_ends)
        log(f"rolling out {episodes} runs of {context_path(chain)} for the start states")
        ends = chain_end_states(self.domain, self.policies(chain), episodes, self.seed + 555, self.plan_start(chain))
        starts = ends[len(self.context) - 1]
        upstream_ends = ends[-1] if retrains == "downstream" else recorded_ends
        log(f"  {len(starts)} reached {self.upstream.name}" + (f", {len(upstream_ends)} of those it finished"
                                                              if retrains == "downstream" else ""))
        if len(starts) == 0 or len(upstream_ends) == 0:
            raise RetreadError(f"in {episodes} runs of {context_path(chain)} from its origin the plan never "
                               f"got {'past' if len(starts) else 'to'} {self.upstream.name}; repair the earlier pairs first")
        rolled = {"upstream_ends": upstream_ends} if retrains == "downstream" else {}  # else the recorded set: not copied
        write_npz_atomic(file, upstream_starts=starts, made_from=made_from, **rolled)
        return StartPools(starts, upstream_ends)

    def suffix_feasibility(self, run_dir: Path, episodes: int, log=print) -> tuple[SuffixFeasibility, FeatureView, float]:
        """F_k of the downstream and ``then``, the downstream starts it is fitted on, and the share of the runs that
        got to the upstream: from ``episodes`` runs of the whole plan from its first option's origin, where the plan
        really starts the downstream and whether the rest of it then succeeds; with nothing after the downstream, its
        own recorded episodes too (they sample the same function, over its whole origin set). The runs are kept with
        the run (``suffix_rollouts.npz``, with the policies' hashes) so that a resume fits the same F_k."""
        chain = [*(self.context or ()), (self.upstream.name, self.upstream_variant),
                 (self.downstream.name, self.downstream_variant), *(self.then or ())]
        made_from = self.made_from(chain)
        file = run_dir / "suffix_rollouts.npz"
        saved = saved_rollouts(file, made_from, log)
        if saved is not None and "prefix_success" not in saved:
            log(f"{file} was rolled out before the runs reaching {self.upstream.name} were counted; rolling it out again")
            saved = None
        if saved is not None:
            starts, success, prefix_success = saved["downstream_starts"], saved["success"], float(saved["prefix_success"])
        else:
            log(f"rolling out {episodes} runs of {context_path(chain)} for the suffix feasibility")
            outcomes = measure_chain(self.domain, self.policies(chain), episodes, self.seed + 556, self.plan_start(chain))
            starts, success = suffix_samples(outcomes, len(self.context or ()) + 1)
            if len(starts) == 0:
                raise RetreadError(f"in {episodes} runs of {context_path(chain)} from its origin the plan never got "
                                   f"to {self.downstream.name}; repair the earlier pairs first")
            prefix_success = float(np.mean([len(o.steps) > len(self.context or ()) for o in outcomes]))
            write_npz_atomic(file, downstream_starts=starts, success=success, made_from=made_from,
                             prefix_success=prefix_success)
        suffix = context_path(chain[len(self.context or ()) + 1:])
        log(f"  {len(starts)} runs reached {self.downstream.name}, {success.mean():.0%} of them finished {suffix}")
        if not self.then:  # the suffix is the downstream alone: its own episodes are samples of F_k too
            own = self.downstream.episodes
            starts, success = np.vstack([starts, own.features]), np.concatenate([success, own.extras["success"]])
        view = self.downstream.layout.view(starts)
        return SuffixFeasibility(self.domain.oracle_embedding(view), success), view, prefix_success

    def made_from(self, chain: list[tuple[str, str | None]]) -> np.ndarray:
        """The policies' hashes a rollout of ``chain`` is kept with: another policy anywhere rolls it out again."""
        return np.array([self.library.entry(*c).manifest["files"]["model.zip"] for c in chain])

    def policies(self, chain: list[tuple[str, str | None]]) -> list:
        return [(name, self.library.option(name, variant).policy) for name, variant in chain]

    def plan_start(self, chain: list[tuple[str, str | None]]) -> StatePool | None:
        first, first_variant = chain[0]
        return trained_start(self.library.record(first, first_variant), first_variant)


def saved_rollouts(file: Path, made_from: np.ndarray, log=print) -> dict | None:
    """The arrays of ``file`` if it was rolled out from the policies ``made_from`` (a resume), else None."""
    if not file.exists():
        return None
    with np.load(file) as saved:
        if "made_from" in saved and np.array_equal(saved["made_from"], made_from):
            return dict(saved)
    log(f"{file} was rolled out from other policies; rolling it out again")
    return None


def trained_start(record: OptionRecord, variant: str | None) -> StatePool | None:
    """Where an option starts when nothing runs before it: its own origin (None), or for an adapted entry the states
    it was trained from."""
    return StatePool(record.origin.states) if variant else None


def check_target(target: float) -> None:
    """A task success rate, as ``--target`` takes it."""
    if not 0 < target <= 1:
        raise RetreadError(f"--target {target} is not a task success rate; pass a number in (0, 1], e.g. --target 0.9")


def minimum_budget(domain, option: str) -> int:
    """The fewest steps training ``option`` can converge in: its random steps, then one evaluation."""
    config = option_config(domain, option)
    return int(config.algo_kwargs.get("learning_starts", 100)) + config.eval_every


def made_for_target(manifest: dict) -> float:
    """The task success an adapted entry was made for (entries from before the field: the default)."""
    return manifest.get("target", DEFAULT_TARGET)


class Adapter(ABC):
    name: str
    retrains: str  # "upstream" or "downstream"
    aims_at_target = False  # True: its bar follows from the task's target, which its entries record (``target``)
    warm_starts = False  # True: continues the retrained option's own policy instead of starting from scratch
    plans_ahead = False  # True: trained against the options after the downstream too (``then``)
    # True (a downstream method): trained from where the plan's whole context and the upstream really leave it, reused
    # only from an entry made in that whole context
    in_context = False
    # True: run on every pair of a plan, composable or not, left to right, each chained from the one before
    every_pair = False
    context_rollouts = CONTEXT_ROLLOUTS  # prefix runs its start states come from
    failure_penalty = 0.0  # what a violation costs the learner beyond the option's reward (TrainConfig.failure_penalty)
    eval_episodes = 0  # episodes an evaluation runs at least (beyond the YAML's eval_episodes)

    @property
    def uses_downstream_variant(self) -> bool:
        """Made from the adapted downstream a plan runs (``downstream_variant``): trained against it (a method that
        plans ahead) or warm-started from it (a downstream method that warm-starts)."""
        return self.plans_ahead or (self.warm_starts and self.retrains == "downstream")

    @abstractmethod
    def job(self, pair: PairToAdapt) -> TrainingJob:
        """The training job that produces the adapted option."""

    def success_bar(self, pair: PairToAdapt) -> float | None:
        """The bar its convergence is judged by, once :meth:`prepare` has run (None: the retrained option's YAML)."""
        return None

    def describe(self) -> str:
        return (self.__doc__ or self.name).strip().splitlines()[0]

    def prepare(self, pair: PairToAdapt, run_dir: Path, episodes: int, log=print) -> None:
        """Roll out (or read back) what the run measures and trains from, before either."""
        pair.run_dir = run_dir
        pair.pools = pair.start_pools(run_dir, self.retrains, episodes, log)

    def variant(self, upstream: str, downstream: str, upstream_variant: str | None = None,
                context: Context | None = None, then: Context | None = None, downstream_variant: str | None = None) -> str:
        chain = f"{context_label(context)}-" if context else ""
        rest = f"-{context_label(then)}" if then else ""
        return (f"{self.retrained(upstream, downstream)}__{self.name}__{chain}{upstream_variant or upstream}-"
                f"{downstream_variant or downstream}{rest}")

    def check_chain(self, upstream_variant: str | None, then: Context | None = None,
                    downstream_variant: str | None = None) -> None:
        if upstream_variant is not None and self.retrains == "upstream" and not self.warm_starts:
            continuing = ", ".join(a.name for a in ADAPTERS.values() if a.retrains == "upstream" and a.warm_starts)
            raise RetreadError(f"{self.name} trains the upstream option from scratch; it cannot continue the adapted "
                               f"{upstream_variant!r} ({continuing} can); pass the options before it with --after")
        ahead = ", ".join(a.name for a in ADAPTERS.values() if a.plans_ahead)
        if then and not self.plans_ahead:
            raise RetreadError(f"{self.name} is trained against the downstream alone; --then is for {ahead}")
        if downstream_variant is not None and not self.uses_downstream_variant:
            users = ", ".join(a.name for a in ADAPTERS.values() if a.uses_downstream_variant)
            raise RetreadError(f"{self.name} is made without the downstream's policy; --downstream-variant (the adapted "
                               f"downstream a plan runs) is for {users}")

    @validated
    def adapt(self, library: Library, upstream: str, downstream: str, budget: int, *, seed: int = 0,
              upstream_variant: str | None = None, context: Context | None = None,
              measure_episodes: int = DEFAULT_MEASURE_EPISODES,
              force: bool = False, log=print, progress: bool = False, then: Context | None = None,
              downstream_variant: str | None = None, target: float = DEFAULT_TARGET) -> Adaptation:
        """Adapt the pair; ``upstream_variant`` is the adapted upstream the plan runs (a downstream method chains from
        it, an upstream method that warm-starts continues it),
        ``context`` the options run before the upstream in the plan, ``then`` those run after the downstream and
        ``downstream_variant`` the adapted downstream the plan runs (trained against, or warm-started from), ``target``
        the task success the plan is repaired for (rm-suffix-refit's bar); ``force`` publishes even a run that measures
        below the zoo entry it replaces."""
        check_target(target)
        domain = library.domain
        # an id anywhere: the long name, which names, caches and manifests are keyed by
        upstream_variant, downstream_variant = library.variant_name(upstream_variant), library.variant_name(downstream_variant)
        context, then = (tuple((o, library.variant_name(v)) for o, v in c) if c else None for c in (context, then))
        self.check_chain(upstream_variant, then, downstream_variant)
        pair = PairToAdapt(library, library.record(upstream, upstream_variant), library.record(downstream, downstream_variant),
                           seed, library.oracle(seed=seed), upstream_variant, context, then=then,
                           downstream_variant=downstream_variant, target=target)
        against = (then, downstream_variant)  # what a method that plans ahead is trained against (or warm-started from)
        check_adjacent(pair)
        retrained = self.retrained(upstream, downstream)
        variant = self.variant(upstream, downstream, upstream_variant, context, *against)
        cached = self.reusable(library, upstream, downstream, upstream_variant, budget, context, *against)
        least = minimum_budget(domain, retrained)
        if cached is None and budget < least:  # what is in the zoo is reused whatever it cost
            raise RetreadError(f"a budget of {budget} steps cannot converge: training first collects its random steps "
                               f"and then evaluates; use --budget {least} or more")
        if cached is not None:
            m = cached.manifest
            # measured success is the manifest's; the prediction is today's oracle's (the one recorded may predate it)
            before, after = ({**m[when], **self._pair_quality(pair, library, upstream, downstream, v, None, seed)}
                             for when, v in (("before", None), ("after", variant)))
            note = "reused from the zoo"
            if self.aims_at_target and made_for_target(m) != target:
                # one entry per pair and context: another target reuses it rather than train a second under its name
                note += (f" (made for a {made_for_target(m):.0%} task, not {target:.0%}; move {cached.path} aside "
                         f"to train it for this target)")
            return Adaptation(self.name, upstream, downstream, m["option"], variant, m["steps"], m["converged"], m["curve"],
                              before, after, cached, cached=True, note=note,
                              upstream_variant=upstream_variant, context=context, then=then,
                              downstream_variant=downstream_variant)
        config = option_config(domain, retrained, total_steps=budget, seed=seed)
        run_dir = adaptation_run_dir(domain, variant, seed)
        with exclusive_dir(run_dir, "adapted"):  # from measuring before to measuring after: a second request is refused at once
            self.prepare(pair, run_dir, min(config.result_episodes, self.context_rollouts), log)
            bar = self.success_bar(pair)
            config.success_threshold = config.success_threshold if bar is None else bar
            config.failure_penalty = max(config.failure_penalty, self.failure_penalty)
            config.eval_episodes = max(config.eval_episodes, self.eval_episodes)
            before = self._pair_quality(pair, library, upstream, downstream, None, measure_episodes, seed)
            log(f"adapting {upstream} → {downstream} with {self.name}: training {self.retrains} option in {run_dir}")
            result = TrainResult.from_run(run_dir)
            if result is None or not (result.converged or result.steps >= budget):  # else: finished, not yet published
                result = train(self.job(pair), config, run_dir, resume=has_checkpoint(run_dir), progress=progress, log=log)
            entry = publish(run_dir, adapted_dir(library.root, variant, result.converged), {
                "name": variant, "kind": "adapted", "method": self.name, "pair": [upstream, downstream],
                "upstream_variant": upstream_variant, "context": [list(c) for c in context] if context else None,
                "then": [list(c) for c in then] if then else None, "downstream_variant": downstream_variant,
                "budget": budget, "parents": self.parents(library, upstream, downstream, upstream_variant, context, *against),
                "command": self.command(library, upstream, downstream, budget, seed, upstream_variant, context, *against)
                + (f" --target {target:g}" if target != DEFAULT_TARGET else ""),
                **({"target": target} if self.aims_at_target else {}),
            }, force=force)
            earlier = adapted_dir(library.root, variant, not result.converged)  # published there before this resume
            if earlier.exists():
                shutil.rmtree(earlier)
            after = self._pair_quality(pair, library, upstream, downstream, variant, measure_episodes, seed)
            write_json_atomic(entry.path / "manifest.json", entry.manifest | {"before": before, "after": after})
        entry = read_entry(entry.path)
        note = "" if result.converged else "did not converge within the budget: kept as a partial policy, marked converged=false, never used as converged"
        return Adaptation(self.name, upstream, downstream, retrained, variant, result.steps, result.converged,
                          result.curve, before, after, entry, note=note, upstream_variant=upstream_variant, context=context,
                          then=then, downstream_variant=downstream_variant)

    def retrained(self, upstream: str, downstream: str) -> str:
        return upstream if self.retrains == "upstream" else downstream

    def command(self, library: Library, upstream: str, downstream: str, budget: int, seed: int = 0,
                upstream_variant: str | None = None, context: Context | None = None, then: Context | None = None,
                downstream_variant: str | None = None) -> str:
        """The ``retread adapt`` command that makes (or resumes) this adaptation."""
        return (f"retread adapt {upstream} {downstream} --method {self.name} --budget {budget} --seed {seed} "
                f"--domain {library.domain.name}" + (f" --upstream-variant {upstream_variant}" if upstream_variant else "")
                + (f" --downstream-variant {downstream_variant}" if downstream_variant else "")
                + (f" --after {','.join(context_names(context))}" if context else "")
                + (f" --then {','.join(context_names(then))}" if then else ""))

    @staticmethod
    def parents(library: Library, upstream: str, downstream: str, upstream_variant: str | None,
                context: Context | None = None, then: Context | None = None, downstream_variant: str | None = None) -> dict:
        """SHA-256 of the policies an adaptation is made from (the pair, the context's and those run after it): a
        cached one counts only for these. Keyed by option; an option the plan runs twice is keyed by its position too."""
        hashes = {}
        chain = [*(context or ()), (upstream, upstream_variant), (downstream, downstream_variant), *(then or ())]
        for position, (option, variant) in enumerate(chain):
            hashes[option if option not in hashes else f"{option}@{position}"] = \
                library.entry(option, variant).manifest["files"]["model.zip"]
        return hashes

    def cached(self, library: Library, upstream: str, downstream: str, upstream_variant: str | None = None,
               context: Context | None = None, then: Context | None = None,
               downstream_variant: str | None = None) -> ZooEntry | None:
        """This pair's adaptation in the zoo, if it was made from the zoo's current parents and measured."""
        variant = self.variant(upstream, downstream, upstream_variant, context, then, downstream_variant)
        retrained = self.retrained(upstream, downstream)
        needed = [(retrained, variant), (upstream, upstream_variant), (downstream, downstream_variant), *(context or ()),
                  *(then or ())]
        if not all(library.has(option, v) for option, v in needed):
            return None
        entry = library.entry(retrained, variant)
        m = entry.manifest
        if (m.get("parents") != self.parents(library, upstream, downstream, upstream_variant, context, then, downstream_variant)
                or "after" not in m):
            return None  # made from other parents, or interrupted before it was measured
        return entry

    def reusable(self, library: Library, upstream: str, downstream: str, upstream_variant: str | None,
                 budget: int, context: Context | None = None, then: Context | None = None,
                 downstream_variant: str | None = None) -> ZooEntry | None:
        """The cached adaptation :meth:`adapt` returns without training: converged, or failed within ``budget``."""
        entry = self.cached(library, upstream, downstream, upstream_variant, context, then, downstream_variant)
        return entry if entry is not None and final(entry, budget) else None

    def _pair_quality(self, pair: PairToAdapt, library: Library, upstream: str, downstream: str, variant: str | None,
                      episodes: int | None, seed: int) -> dict:
        """Predicted (and, unless ``episodes`` is None, measured) success of the pair, as the plan runs it."""
        (_, up_variant), (_, down_variant) = pair_options(upstream, downstream, pair.upstream_variant,
                                                          self.retrained(upstream, downstream) if variant else None, variant,
                                                          pair.downstream_variant)
        up_record, down_record = library.record(upstream, up_variant), library.record(downstream, down_variant)
        predicted = pair.oracle.pair(up_record, down_record)
        quality = {"predicted": predicted.predicted_success, "verdict": predicted.verdict}
        if pair.context is not None:  # the pair as the plan runs it: the upstream starts from the context's ends
            before = pair.context_records
            prefix = pair.oracle.sequence([*before, up_record, down_record]).prefix_success
            quality["predicted"] = prefix[-1] / max(prefix[len(before) - 1], 1e-9)
        if episodes is None:
            return quality
        if pair.context is not None:
            start = pair.upstream_start
        else:  # an adapted upstream this pair chains from starts where it was trained to; a retrained one at its origin
            start = trained_start(up_record, up_variant) if up_variant == pair.upstream_variant else None
        measured = measure_pair(library, (upstream, up_variant), (downstream, down_variant), episodes, seed + 777, start)
        if pair.then:  # what a method that plans ahead is trained for: the pair and every option after it
            quality["suffix_measured"] = measure_pair(library, (upstream, up_variant), (downstream, down_variant),
                                                      episodes, seed + 777, start, pair.then)
        return quality | {"measured": measured}


def final(entry: ZooEntry, budget: int | None) -> bool:
    """An adaptation that is done: converged, or failed within ``budget`` (None: any budget); else a larger budget resumes it."""
    return entry.manifest["converged"] or budget is None or budget <= entry.manifest["budget"]


def pair_label(library: Library, manifest: dict) -> str:
    """An adapted entry's pair as the plan runs it: ``carry→place``, with the option run before the upstream
    (``lift→carry→place``) and an adapted upstream it chains from, marked by its method
    (``lift→carry[rm-support-finetune]→place``, ``lift→carry[origin]→place``); the options run before it,
    if it was made in a context (``reach→grasp→lift→carry[rm-support-finetune]→place``), an adapted one by its id."""
    upstream, downstream = manifest.get("pair") or ("?", "?")
    chained_from = manifest.get("upstream_variant")
    context = as_context(manifest.get("context"))
    before = "".join(f"{short_id(name)}→" for name in context_names(context or ()))
    if chained_from and library.has(upstream, chained_from):
        chained = library.entry(upstream, chained_from).manifest
        if context:  # its own context says what ran before the upstream
            label = f"{before}{upstream}"
        else:
            label = pair_label(library, chained)
            if chained["option"] == chained["pair"][0]:  # a result method: drop the pair's downstream, which is this one's
                label = label.rsplit("→", 1)[0]
        return f"{label}[{chained['method']}]→{downstream}"
    return f"{before}{short_id(chained_from) if chained_from else upstream}→{downstream}"


def measure_pair(library: Library, upstream: tuple[str, str | None], downstream: tuple[str, str | None], episodes: int,
                 seed: int, start=None, then: Context = ()) -> dict:
    """Run the pair (and the options ``then`` after it) ``episodes`` times from ``start`` (default: the upstream's own
    origin): measured success of them all."""
    if episodes <= 0:
        return rate_with_interval([])
    options = [(name, library.option(name, variant).policy) for name, variant in (upstream, downstream, *then)]
    return rate_with_interval([c.success for c in measure_chain(library.domain, options, episodes, seed, start)])


def check_adjacent(pair: PairToAdapt) -> None:
    """A pair is adjacent when the upstream's real end states satisfy the downstream's INIT (connected);
    so is each option of the context and the next, and of the options run after it."""
    chain = [*pair.context_records, pair.upstream, pair.downstream, *(pair.library.record(*c) for c in pair.then or ())]
    for upstream, downstream in zip(chain, chain[1:]):
        ends = upstream.successful_ends()
        if len(ends) == 0:
            raise RetreadError(f"{upstream.name} never succeeded in its recorded result set; retrain it before adapting")
        connected = pair.oracle.connected(ends.view(), downstream)
        if connected < 0.9:
            raise RetreadError(
                f"{upstream.name} and {downstream.name} are not adjacent in any plan: only {connected:.0%} of "
                f"{upstream.name}'s end states satisfy INIT of {downstream.name}; adapt a pair that a plan chains"
            )


class OriginAdapter(Adapter):
    """Origin (paper): a new downstream policy trained from where the upstream option really ends.

    On every pair of a plan, as the paper applies it (its Section 5: a new policy has a new result set, so the pair
    after it needs the method too, composable before or not)."""

    name, retrains, every_pair = "origin", "downstream", True

    def job(self, pair):
        return option_job(pair.domain, pair.downstream.name, start=pair.upstream_ends)


class OriginFinetuneAdapter(Adapter):
    """Origin-finetune (ours): warm-start the downstream policy, train from upstream ends mixed with its own origin.

    Converged means converged from the upstream's ends alone: judged on the mix, a downstream already sure of its
    own origin passes with the pair still failing (door turn after grasp: 96 % on the mix at step 0, 82.5 % from
    grasp's ends)."""

    name, retrains, warm_starts = "origin-finetune", "downstream", True

    def job(self, pair):
        return self.finetune_job(pair, pair.upstream_ends, pair.upstream_ends)

    def finetune_job(self, pair: PairToAdapt, trained_from: StatePool, judged_from: StatePool) -> TrainingJob:
        start = Mixture([(trained_from, 0.5), (OwnOrigin(), 0.5)])
        return option_job(pair.domain, pair.downstream.name, start=start, judged_from=judged_from,
                          warm_start=continued_model(pair.library, pair.downstream.name, pair.downstream_variant))


class ChainFinetuneAdapter(OriginFinetuneAdapter):
    """Chain-finetune (ours): origin-finetune where the plan really starts the downstream, to 98 % on held-out starts.

    The starts are the ends of live runs of the plan so far (``--after`` the options before the upstream, each as
    already repaired); :data:`HELD_OUT` of them are never trained from, and the bar is judged on those, so that it
    measures the chain rather than the starts the policy has practised. Run on every pair of a plan, left to right.
    """

    name, in_context, every_pair, context_rollouts = "chain-finetune", True, True, CHAIN_ROLLOUTS
    # a violation ends the plan: it costs what a success earns. Without it the discount makes a gamble pay: the
    # Kinova3 place fine-tuned after carry dropped the cup from ~10 cm (6 steps, 1 in 5 tipped) rather than lower it
    failure_penalty = TERM_BONUS

    def success_bar(self, pair):
        # no higher than the option itself reaches from its own origin (the low end of its 95 % interval): Kinova3
        # place succeeds 97.9 % [96.8, 98.6] there, and a fine-tune that must beat its own option never converges.
        # The zoo's own option, not the adapted one warm-started from: that one's own origin is where it was
        # trained in some chain, and a place fine-tuned from one that succeeded 82 % there was held to 79.5 %
        outcomes = pair.library.record(pair.downstream.name, None).result.extras["success"].astype(bool)
        return min(CHAIN_SUCCESS, wilson_interval(int(outcomes.sum()), len(outcomes))[0])

    def prepare(self, pair, run_dir, episodes, log=print):
        super().prepare(pair, run_dir, episodes, log)
        held = self.held_out(pair)
        if held.all() or not held.any():  # before anything is measured: a pool this small has nothing to judge on
            raise RetreadError(f"only {len(held)} runs of the plan finished {pair.upstream.name}: too few to train "
                               f"{pair.downstream.name} from and judge it on others; repair {pair.upstream.name} first")

    @staticmethod
    def held_out(pair: PairToAdapt) -> np.ndarray:
        return held_out_starts(len(pair.pools.upstream_ends), pair.seed)

    def job(self, pair):
        ends, held = pair.pools.upstream_ends, self.held_out(pair)
        return self.finetune_job(pair, StatePool(ends[~held]), StatePool(ends[held]))


def held_out_starts(n: int, seed: int) -> np.ndarray:
    """Which of a chain-finetune run's ``n`` starts it never trains from: drawn from the run's seed, so a resume (and
    anyone measuring the run afterwards) holds out the same."""
    return np.random.default_rng(seed + 558).random(n) < HELD_OUT


class GoalSampleAdapter(Adapter):
    """Result method (paper): a new upstream policy trained to end at one chosen sample of the downstream origin set."""

    retrains = "upstream"

    def __init__(self, name: str):
        self.name = name

    def describe(self):
        return {"rm-centroid": "RM-Centroid (paper): upstream retrained to end at the O_j sample nearest its centroid",
                "rm-median": "RM-Median (paper abstract): upstream retrained to end at the medoid of O_j",
                "rm-density": "RM-Density (paper): upstream retrained to end at the O_j sample with the most neighbours"}[self.name]

    def goal(self, pair):
        pos, quat = pair.domain.start_pose(pair.downstream.name, pair.downstream.origin.view())
        i = GOALS[self.name](np.asarray(pos), np.asarray(quat))
        return pos[i], quat[i]

    def job(self, pair):
        goal_pos, goal_quat = self.goal(pair)
        pose = lambda f, _d=pair.domain, _o=pair.downstream.name: _d.start_pose(_o, f)  # noqa: E731
        task = GoalPoseTask(pair.upstream.spec, pose, goal_pos, goal_quat)
        return option_job(pair.domain, pair.upstream.name, task=task, start=pair.upstream_start)


class SupportAdapter(Adapter):
    """RM-Support (ours): upstream retrained to end anywhere the downstream competence model predicts success."""

    name, retrains = "rm-support", "upstream"

    def job(self, pair):
        down = pair.downstream
        competence = pair.oracle.competence(down)
        good = down.origin.subset(competence.predict(pair.domain.oracle_embedding(down.origin.view())) >= SUPPORTED)
        if len(good) == 0:
            raise RetreadError(f"{down.name}'s competence model predicts success nowhere in its origin set; retrain it first")
        return self.support_job(pair, competence, good.view(), SUPPORTED)

    def support_job(self, pair: PairToAdapt, model, good: FeatureView, bar: float) -> TrainingJob:
        """Train the upstream to end where ``model`` (a competence model's ``predict``) is at least ``bar``, shaped
        towards the downstream starts ``good`` where it is."""
        return self.upstream_job(pair, nearest_start_task(pair, SupportTask, model, good, min_competence=bar))

    def upstream_job(self, pair: PairToAdapt, task) -> TrainingJob:
        """The upstream trained on ``task`` from where the plan starts it, warm-started if the method is: from the
        adapted upstream the plan runs, if given, else the zoo's own."""
        warm_start = continued_model(pair.library, pair.upstream.name, pair.upstream_variant) if self.warm_starts else None
        return option_job(pair.domain, pair.upstream.name, task=task, warm_start=warm_start, start=pair.upstream_start)


def continued_model(library: Library, option: str, variant: str | None) -> Path:
    """The policy a warm-starting method continues: the entry's model (a residual entry's cannot be)."""
    scratch = ", ".join(a.name for a in ADAPTERS.values() if not a.warm_starts)
    return warm_start_model(library.entry(option, variant), f"adapt it with a method that trains from scratch ({scratch})")


def nearest_start_task(pair: PairToAdapt, task_class, model, good: FeatureView, **task_kwargs):
    """A ``task_class`` task (:mod:`.tasks`) for the upstream, shaped toward the downstream starts ``good``."""
    pos, quat = pair.domain.start_pose(pair.downstream.name, good)
    pose = lambda f, _d=pair.domain, _o=pair.downstream.name: _d.start_pose(_o, f)  # noqa: E731
    return task_class(pair.upstream.spec, pose, pair.domain.oracle_embedding, model, pos, quat, **task_kwargs)


class SupportFinetuneAdapter(SupportAdapter):
    """RM-Support-finetune (ours): RM-Support warm-started from the upstream's own policy, which already does its job."""

    name, warm_starts = "rm-support-finetune", True


@dataclass
class SuffixFit:
    """What a method that plans ahead is trained against: F_k of the downstream and the options after it, the plan's
    downstream starts it is fitted on (``starts``) and those where it is high (``good``, which shaping aims for),
    the bar on the mean of success x F_k where the upstream ends, and how often the plan gets to the upstream."""

    feasibility: SuffixFeasibility
    starts: FeatureView
    good: FeatureView
    bar: float
    prefix_success: float


class SuffixFinetuneAdapter(SupportFinetuneAdapter):
    """RM-Suffix-finetune (ours): the upstream warm-started and fine-tuned to end where the rest of the plan succeeds."""

    # The suffix feasibility F_k of the downstream and the options after it (``then``) is fitted on rollouts of the
    # plan, judged by what they really do from where the upstream leaves them (T-STAR's discriminator, Sequential
    # Dexterity's backward fine-tuning). The upstream still stops at its TERM, as a plan stops it; succeeding there
    # pays TERM_BONUS x F_k (:class:`SuffixBonusTask`). A bar on F_k instead (RM-Support's) was measured to fail:
    # the Kinova3 grasp ended above F_lift >= 0.88 from 3 % of its starts, and never after 40k steps of training.
    name, plans_ahead = "rm-suffix-finetune", True

    def prepare(self, pair, run_dir, episodes, log=print):
        super().prepare(pair, run_dir, episodes, log)
        feasibility, starts, prefix_success = pair.suffix_feasibility(run_dir, episodes, log)
        scores = feasibility.predict(pair.domain.oracle_embedding(starts))
        bar = min(SUPPORTED, float(np.quantile(scores, 1 - BEST_SHARE)))
        if bar < min(SUPPORTED, feasibility.rate + SUFFIX_GAIN):  # F_k is flat, and low: no end is much better
            raise RetreadError(f"the rest of the plan succeeds about as often ({feasibility.rate:.0%}) from wherever "
                               f"{pair.upstream.name} leaves {pair.downstream.name}: ending elsewhere would not help; "
                               "repair a later pair first")
        pair.suffix = SuffixFit(feasibility, starts, starts.layout.view(starts.array[scores >= bar]), bar, prefix_success)
        self.log_aim(pair, log)

    def log_aim(self, pair: PairToAdapt, log) -> None:
        up, down, fit = pair.upstream.name, pair.downstream.name, pair.suffix
        log(f"  {up} is trained to end where F_{down} is high: its bar, the mean of success x F_{down} where it ends, "
            f"is {fit.bar:.2f} (now {fit.feasibility.rate:.2f} in the plan)")

    def success_bar(self, pair):
        return pair.suffix.bar

    def suffix_task(self, pair: PairToAdapt) -> SuffixBonusTask:
        return nearest_start_task(pair, SuffixBonusTask, pair.suffix.feasibility, pair.suffix.good)

    def job(self, pair):
        task, layout = self.suffix_task(pair), pair.domain.layout
        job = self.upstream_job(pair, task)
        job.score = lambda e: task.predicted(layout.view(e.end_features)) if e.success else 0.0
        return job


class SuffixRefitAdapter(SuffixFinetuneAdapter):
    """RM-Suffix-refit (ours): rm-suffix-finetune whose F_k is refitted on live runs of the plan as the upstream learns."""

    # F_k fitted once is judged where the plan's rollouts went before training, and a policy that learns to end
    # elsewhere finds where it is wrong: twice on Kinova3 (carry -> place fell 82.5 -> 69.0 % while F_place predicted
    # 89 %; reach -> grasp 97.5 -> 88.5 %). So, as T-STAR alternates its discriminator with the policies, every
    # evaluation runs the upstream as it now is and the rest of the plan after it, refits F_k on those runs too
    # (:class:`SuffixJudge`), and judges the upstream by how often they all succeed, not by F_k.
    name, eval_episodes = "rm-suffix-refit", REFIT_ROLLOUTS
    failure_penalty = TERM_BONUS  # judged by the plan, which a violation ends (as chain-finetune)
    aims_at_target = True

    def log_aim(self, pair, log):
        super().log_aim(pair, log)
        log(f"  judged instead by live runs of {pair.upstream.name} and the rest of the plan at every evaluation, "
            f"which F_{pair.downstream.name} is refitted on: its bar is {self.success_bar(pair):.1%} of those runs "
            f"succeeding (a {pair.target:.0%} task, {pair.suffix.prefix_success:.1%} of the plan's runs get to "
            f"{pair.upstream.name})")

    def success_bar(self, pair):
        """Of the live runs of the upstream and the rest of the plan, the share that must all succeed."""
        return min(REFIT_MAX_BAR, max(SUPPORTED, pair.target / max(pair.suffix.prefix_success, 1e-9)))

    def job(self, pair):
        task = self.suffix_task(pair)
        job = self.upstream_job(pair, task)
        job.judge = SuffixJudge(pair, task, pair.run_dir / REFITS_FILE)
        return job


class SuffixJudge(Judge):
    """Judges the upstream by live runs of it and the rest of the plan from where the plan starts it, and refits the
    task's F_k on where each run started the downstream and whether the rest succeeded; the runs are kept in
    ``file`` (with the step they were made at and the rest of the plan's hashes), so a resume refits the same F_k."""

    def __init__(self, pair: PairToAdapt, task: SuffixBonusTask, file: Path):
        self.pair, self.task, self.file = pair, task, file
        rest = [(pair.downstream.name, pair.downstream_variant), *(pair.then or ())]
        self.rest, self.made_from = pair.policies(rest), pair.made_from(rest)
        self.steps, self.starts, self.success = np.zeros(0, dtype=int), np.zeros((0, pair.domain.layout.size)), np.zeros(0, dtype=bool)

    def __call__(self, policy, episodes, seed, steps):
        pair = self.pair
        outcomes = measure_chain(pair.domain, [(pair.upstream.name, policy), *self.rest], episodes, seed,
                                 pair.upstream_start)
        starts, success = suffix_samples(outcomes, 1)
        if len(starts):
            self.steps = np.concatenate([self.steps, np.full(len(starts), steps)])
            self.starts, self.success = np.vstack([self.starts, starts]), np.concatenate([self.success, success])
            write_npz_atomic(self.file, steps=self.steps, starts=self.starts, success=self.success, made_from=self.made_from)
            self._refit()
        return float(np.mean([o.success for o in outcomes]))

    def restore(self, steps):
        saved = saved_rollouts(self.file, self.made_from)
        if saved is not None:
            kept = saved["steps"] <= steps
            self.steps, self.starts, self.success = saved["steps"][kept], saved["starts"][kept], saved["success"][kept]
            self._refit()

    def _refit(self) -> None:
        fit, layout = self.pair.suffix, self.pair.downstream.layout
        starts = np.vstack([fit.starts.array, self.starts])
        success = np.concatenate([fit.feasibility.success.astype(bool), self.success])
        self.task.model = SuffixFeasibility(self.pair.domain.oracle_embedding(layout.view(starts)), success)


ADAPTERS: dict[str, Adapter] = {
    a.name: a
    for a in (
        OriginAdapter(),
        OriginFinetuneAdapter(),
        ChainFinetuneAdapter(),
        GoalSampleAdapter("rm-centroid"),
        GoalSampleAdapter("rm-median"),
        GoalSampleAdapter("rm-density"),
        SupportAdapter(),
        SupportFinetuneAdapter(),
        SuffixFinetuneAdapter(),
        SuffixRefitAdapter(),
    )
}


# what repair and evaluation call the choices that are not an adapter
RESERVED_NAMES = ("none", "auto", "independent")


def get_adapter(name: str) -> Adapter:
    return ADAPTERS[choose("adaptation method", name, ADAPTERS)]


def register_adapter(adapter: Adapter) -> None:
    """Make ``adapter`` a repair method by its ``name``: ``plan_and_execute(..., method=name)``, a variant of
    ``evaluate`` and one more candidate that ``method="auto"`` weighs, also in worker processes.

    ``adapter`` is an instance of an :class:`Adapter` subclass defined at the top level of a module: ``retrains``
    says which option of the pair it retrains (``"upstream"`` or ``"downstream"``), ``warm_starts`` whether it
    continues that option's policy, and :meth:`Adapter.job` returns the training job (its start distribution and
    task; :class:`OriginAdapter` and :class:`SupportAdapter` are short examples; a task whose success asks more
    than the option's TERM sets ``asks_more_than_term``, so that training ends where a plan would). Its adaptations are cached in the
    zoo like the built-in ones. Registering a name again replaces the adapter.
    """
    if not isinstance(adapter, Adapter):
        raise RetreadError(f"register_adapter takes an Adapter instance, got {adapter!r}")
    if adapter.name in RESERVED_NAMES:
        raise RetreadError(f"an adapter cannot be called {adapter.name!r}: {', '.join(RESERVED_NAMES)} name other choices")
    choose(f"retrains of adapter {adapter.name!r}", adapter.retrains, ("upstream", "downstream"))
    ADAPTERS[adapter.name] = adapter
    remember(register_adapter, adapter)
