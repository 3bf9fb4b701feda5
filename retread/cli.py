"""The ``retread`` command line. Bad input exits with code 2 and one line naming the fix.

Every command is :func:`~retread.errors.validated`: its numbers and names are checked, by the rules the public
API uses, before it does anything.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table
from typer.core import TyperCommand

from retread.errors import RetreadError, choose, validated
from retread.defaults import (
    DEFAULT_ADAPTATION_BUDGET,
    DEFAULT_DOMAIN,
    DEFAULT_EPISODES,
    DEFAULT_EPISODES_PER_SET,
    DEFAULT_ESTIMATOR,
    DEFAULT_MEASURE_EPISODES,
    DEFAULT_METHOD,
    DEFAULT_REPAIR_BUDGET,
    DEFAULT_SETS,
    DEFAULT_TARGET,
    DEFAULT_TASK,
    DEFAULT_THRESHOLD,
    RUNS_DIR,
)


def _listing(names) -> str:
    """``a, b or c``."""
    names = list(names)
    return ", ".join(names[:-1]) + " or " + names[-1] if len(names) > 1 else "".join(names)


def _domains() -> str:
    from retread.domains import domain_names, get_domain

    return _listing(f"{name} ({get_domain(name).summary})" if get_domain(name).summary else name for name in domain_names())


def _adapters() -> str:
    from retread.adaptation.adapters import ADAPTERS

    return _listing(ADAPTERS)


def _task_domains() -> str:
    from retread.planning.htn import task_domain, task_names

    return ", ".join(f"{task}: {task_domain(task)}" for task in task_names())


def _estimators() -> str:
    from retread.composability.oracle import ESTIMATORS

    return _listing(ESTIMATORS)


class _Listings(dict):
    """What the registries hold, by the name an option's help cites it with; each is looked up once, when cited."""

    LISTERS = {"domains": _domains, "task_domains": _task_domains, "adapters": _adapters, "estimators": _estimators}

    def __missing__(self, key: str) -> str:
        self[key] = self.LISTERS[key]()
        return self[key]


_LISTINGS = _Listings()


class RegistryHelp(TyperCommand):
    """A command whose option helps cite the registries (``{domains}``, ``{adapters}``, ...), filled
    in when its help is shown and not at import: listing the adapters or estimators imports their layers (scipy,
    scikit-learn), which running a command that does not need them should not pay for."""

    def format_help(self, ctx, formatter) -> None:
        for param in self.params:
            if param.help and "{" in param.help:
                param.help = param.help.format_map(_LISTINGS)
        super().format_help(ctx, formatter)


app = typer.Typer(add_completion=False, no_args_is_help=True, help="Plan, predict, adapt and execute sequences of trained options.")
zoo_app = typer.Typer(no_args_is_help=True, help="Inspect the shipped trained options.")
app.add_typer(zoo_app, name="zoo")
console = Console()

DomainOpt = typer.Option(DEFAULT_DOMAIN, "--domain", "-d", help="{domains}")
TaskDomainOpt = typer.Option(None, "--domain", "-d", help="{domains}; default: the task's own ({task_domains})")


def _pct(x: float) -> str:
    return f"{100 * x:5.1f}%"


def _interval(d: dict) -> str:
    return f"{_pct(d['rate'])} [{_pct(d['low'])}, {_pct(d['high'])}] n={d['n']}"


def _prediction_table(prediction) -> Table:
    from retread.composability.oracle import ESTIMATORS

    table = Table(title=f"{prediction.task} on {prediction.domain}: pair predictions, {prediction.mode} (no execution)")
    table.add_column("pair")
    for name in ESTIMATORS:
        table.add_column(f"{name}\noverlap → P(pair)", justify="right")
    table.add_column("R_i among\nO_j's starts", justify="right")
    table.add_column("verdict")
    for pair in prediction.pairs:
        cells = [f"{e.overlap:.2f} → {_pct(e.predicted_success)}" for e in pair.estimates.values()]
        style = {"composable": "green", "not composable": "red"}.get(pair.verdict, "yellow")
        table.add_row(f"{pair.upstream} → {pair.downstream}", *cells, _pct(pair.covered), f"[{style}]{pair.verdict}[/{style}]")
    return table


@app.command("predict", cls=RegistryHelp)
@validated
def predict_cmd(
    task: str = typer.Argument(DEFAULT_TASK),
    domain: Optional[str] = TaskDomainOpt,
    estimator: str = typer.Option(DEFAULT_ESTIMATOR, help="{estimators}: which one gives the verdict; the sequence "
                                                     "multiplies value's model under value, else competence's"),
    threshold: float = typer.Option(DEFAULT_THRESHOLD, help="overlap at or above which a pair is called composable"),
    seed: int = typer.Option(0),
    practised: bool = typer.Option(False, help="also read the episodes an option ran from the recorded ends of the one "
                                               "before it (`retread probe OPTION --practised-from UPSTREAM`): no longer a priori"),
    as_json: bool = typer.Option(False, "--json", help="print the prediction as JSON"),
):
    """Plan TASK and predict each pair and the whole sequence, without running anything."""
    from retread.planning.predict import predict

    prediction = predict(task, domain, estimator=estimator, threshold=threshold, seed=seed, practised=practised)
    if as_json:
        print(json.dumps(prediction.to_dict(), indent=2))
        return
    console.print("plan: " + " → ".join(str(s) for s in prediction.plan))
    console.print(_prediction_table(prediction))
    seq = prediction.sequence
    console.print(f"predicted sequence success ({prediction.pairs[0].used}, {prediction.mode}): {_pct(seq.success)} [{_pct(seq.low)}, {_pct(seq.high)}] (95% bootstrap)")


@app.command("run", cls=RegistryHelp)
@validated
def run_cmd(
    task: str = typer.Argument(DEFAULT_TASK),
    domain: Optional[str] = TaskDomainOpt,
    method: str = typer.Option(DEFAULT_METHOD, help="auto (plan-level repair), none, or one adaptation method for every pair judged not composable (see `retread adapt --help`)"),
    budget: int = typer.Option(DEFAULT_REPAIR_BUDGET, help="env steps the repair may train for (0: only repairs already in the zoo; "
                                       "auto: for the whole plan, a named method: per pair)"),
    target: float = typer.Option(DEFAULT_TARGET, help="auto: the predicted task success the plan-level repair aims for"),
    episodes: int = typer.Option(DEFAULT_EPISODES),
    seed: int = typer.Option(0),
    estimator: str = typer.Option(DEFAULT_ESTIMATOR),
    workers: Optional[int] = typer.Option(None, help="worker processes for the episodes (default: every core); the result is the same for any number"),
    as_json: bool = typer.Option(False, "--json"),
):
    """Plan → predict → adapt → execute TASK for N episodes; predicted vs measured success."""
    from rich.progress import Progress

    from retread.experiments.pool import default_workers
    from retread.experiments.run import plan_and_execute

    workers = default_workers() if workers is None else workers

    with Progress(console=console, transient=True, disable=not console.is_terminal) as bar:
        job = bar.add_task(f"executing {task}", total=episodes)
        report = plan_and_execute(task, domain, method=method, episodes=episodes, seed=seed, estimator=estimator,
                                  budget=budget, target=target, workers=workers, on_episode=lambda e, _: bar.advance(job), log=console.log)
    if as_json:
        print(json.dumps(report.to_dict(), indent=2, default=float))
        return
    prediction = report.prediction
    console.print("plan: " + " → ".join(str(s) for s in prediction.plan))
    console.print(_prediction_table(report.independent))
    for reason in report.repair.reasons:
        console.print(f"repair {reason}")
    if report.repair.variants:
        console.print("executing with: " + ", ".join(f"{k} = {v}" for k, v in report.repair.variants.items()))
        console.print(_prediction_table(prediction))
    table = Table(title=f"predicted vs measured, {episodes} episodes, method={method}")
    for col in ("after step", "predicted", "measured (first pass, 95% CI)", "option success (all runs)"):
        table.add_column(col)
    per_option = report.per_option()
    for step, predicted, measured in zip(prediction.plan, prediction.sequence.prefix_success, report.first_pass_prefix()):
        option = per_option.get(step.option)
        table.add_row(str(step), _pct(predicted), _interval(measured), _interval(option) if option else "not run")
    console.print(table)
    low, high = prediction.sequence.interval_for_runs(episodes)
    console.print(f"predicted first pass over {episodes} episodes: {_pct(low)}–{_pct(high)} (95%: the oracle's "
                  f"uncertainty and {episodes} runs' chance)")
    recovered, failed = report.recovered()
    succeeded, launched = report.against_prediction()
    console.print(f"task success (with replanning): {_interval(report.success)}; replanning recovered {recovered} "
                  f"of {failed} first-pass failures; {succeeded} of {launched} options launched though predicted to "
                  f"fail (nothing else to try) succeeded")


@app.command("repair", cls=RegistryHelp)
@validated
def repair_cmd(
    task: str = typer.Argument(DEFAULT_TASK),
    domain: Optional[str] = TaskDomainOpt,
    target: float = typer.Option(DEFAULT_TARGET, help="the predicted task success to reach"),
    budget: int = typer.Option(DEFAULT_REPAIR_BUDGET, help="env steps the whole plan's repairs may train for (0: only what the zoo has)"),
    seed: int = typer.Option(0),
    workers: int = typer.Option(1, help="repairs trained at once: up to WORKERS of a round (other methods for its "
                                        "weakest pair, or repairs independent of it), each on its share of the budget "
                                        "left; the one measured best is applied, the others kept in the zoo"),
    backend: str = typer.Option("local", help="where those run with --workers 2 or more: local (process pool) or ray "
                                              "(run from a folder every node shares: the zoo and runs/ are written there)"),
    address: Optional[str] = typer.Option(None, help="Ray cluster address for --backend ray (default: start a local Ray)"),
):
    """Plan-level repair of TASK: retrain the weakest links of the whole plan until its predicted success reaches
    TARGET or BUDGET is spent; `run --method auto` then uses what it made, from the zoo."""
    from retread.adaptation.library import Library
    from retread.adaptation.selection import repair_plan
    from retread.experiments.evaluation.backends import repair_jobs_runner
    from retread.planning.predict import predict

    run_jobs = repair_jobs_runner(backend, workers, address)  # an unknown backend is refused before anything runs
    plan = predict(task, domain, seed=seed)
    library = Library.of(plan.domain)
    fixes = repair_plan(library, plan.pairs, target=target, budget=budget, seed=seed, train=budget > 0, log=console.log,
                        parallel=workers, run_jobs=run_jobs)
    console.print("plan: " + " → ".join(str(s) for s in plan.plan))
    for reason in fixes.reasons:
        console.print(f"repair {reason}")
    table = Table(title=f"{task} on {library.domain.name}: P(step succeeds | reached), before → after the repair")
    for col in ("step", "before", "after", "after: from", "option used"):
        table.add_column(col)
    for before, after in fixes.estimates:
        table.add_row(before.option, _pct(before.success), _pct(after.success), after.source,
                      fixes.variants.get(after.option, "independent"))
    console.print(table)
    trained = sum(a.samples for a in fixes.adaptations if not a.cached)
    used = sum(library.entry(o, v).manifest["steps"] for o, v in fixes.variants.items())
    console.print(f"samples: {used} in the repairs the plan uses, {trained} trained now")


@app.command("measure-plan", cls=RegistryHelp)
@validated
def measure_plan_cmd(
    task: str = typer.Argument(DEFAULT_TASK),
    domain: Optional[str] = TaskDomainOpt,
    variants: Optional[str] = typer.Option(None, help="the adapted entries the plan runs, option=entry (name or id), "
                                                      "comma-separated; the zoo's own options elsewhere"),
    episodes: int = typer.Option(200),
    seed: int = typer.Option(0),
    accept: bool = typer.Option(False, help="if the plan runs partial entries and measures clearly above every plan "
                                            "`auto` may run (same --seed: a sign test over the runs), accept them: "
                                            "they move to adapted/ and `auto` may run this plan"),
):
    """Measure TASK's plan as a whole (first pass, no replanning) and keep it in the zoo's plans.json: `repair` and
    `run --method auto` then prefer a plan measured higher over their predicted choice, when that one is measured too."""
    from retread.adaptation.library import Library
    from retread.adaptation.plans import PlanLedger, measure_plan
    from retread.planning.predict import predict

    plan = predict(task, domain, seed=seed)
    library = Library.of(plan.domain)
    options = [plan.pairs[0].upstream, *(p.downstream for p in plan.pairs)]
    chosen = {}
    for item in (variants.split(",") if variants else []):
        option, _, entry = item.partition("=")
        choose("option of the plan", option.strip(), options)
        if not entry.strip():
            raise RetreadError(f"--variants {item!r}: name the entry, as option=entry (e.g. grasp=grasp-rm-centroid-1a2b3c)")
        chosen[option.strip()] = library.variant_name(entry.strip())
        library.entry(option.strip(), chosen[option.strip()])  # an unknown entry fails here, before any rollout
    measured = measure_plan(library, options, chosen, episodes, seed)
    command = (f"retread measure-plan {task} --domain {library.domain.name}"
               + (f" --variants {','.join(f'{o}={v}' for o, v in chosen.items())}" if chosen else "")
               + f" --episodes {episodes} --seed {seed}")
    ledger = PlanLedger(library)
    ledger.record(options, chosen, measured, seed, command)
    from retread.skills.zoo import short_id

    console.print(f"{' → '.join(f'{o} ({short_id(chosen[o])})' if o in chosen else o for o in options)}: "
                  f"first pass {_interval(measured)}")
    if accept:
        ledger.accept(options, chosen, log=console.print)


@app.command("train", cls=RegistryHelp)
@validated
def train_cmd(
    option: str,
    domain: str = DomainOpt,
    steps: Optional[int] = typer.Option(None, help="total env steps (default: the YAML's total_steps)"),
    seed: Optional[int] = typer.Option(None),
    resume: bool = typer.Option(False, help="continue the checkpoint in --run-dir"),
    run_dir: Optional[Path] = typer.Option(None, help="default: runs/<domain>/<option>-seed<seed>"),
    publish: bool = typer.Option(True, help="copy the finished option into the zoo"),
    force: bool = typer.Option(False, help="publish even a run that did not converge or measures below the zoo's entry"),
    reuse: Optional[str] = typer.Option(None, help="start from this domain's trained OPTION (e.g. kinova3: the cup's "
                                        "reach, carried to the door) instead of from scratch"),
    residual: bool = typer.Option(False, help="with --reuse: keep the reused policy as it is, acting through the "
                                  "domain's view of the task, and train only a correction on top of it (the YAML's "
                                  "residual_kwargs apply)"),
):
    """Train OPTION independently from its own origin sampler until it converges."""
    from retread.domains import get_domain
    from retread.domains.training import train_independent

    dom = get_domain(domain)
    choose("option", option, dom.option_names)
    result, entry = train_independent(dom, option, steps=steps, seed=seed, resume=resume, run_dir=run_dir,
                                      publish_to_zoo=publish, force=force, progress=sys.stdout.isatty(),
                                      reuse=get_domain(reuse) if reuse is not None else None, residual=residual)
    state = "converged" if result.converged else "did NOT converge (budget exhausted; the best policy so far is kept, marked not converged)"
    console.print(f"{option}: {state} after {result.steps} steps; own-origin success {_interval(result.success)}; {result.wall_time:.0f} s")
    if entry:
        console.print(f"published to {entry.path}")


@app.command("probe", cls=RegistryHelp)
@validated
def probe_cmd(
    option: str,
    domain: str = DomainOpt,
    episodes: Optional[int] = typer.Option(None, help="probe episodes to roll out (default: the YAML's probe_episodes)"),
    seed: Optional[int] = typer.Option(None, help="default: the seed the option was trained with"),
    variant: Optional[str] = typer.Option(None, help="an adapted zoo entry of OPTION to re-probe instead, by its name or its id"),
    result_set: bool = typer.Option(False, help="re-record a result method's result set too, stopped at OPTION's TERM "
                                                "as a plan runs it"),
    practised_from: Optional[str] = typer.Option(None, help="roll OPTION out from the zoo's PRACTISED_FROM's recorded "
                                                            "ends instead: practised episodes, which only `retread "
                                                            "predict --practised` reads, for OPTION after PRACTISED_FROM"),
):
    """Re-roll a zoo option's probe episodes from the domain's probe sampler (for the competence model; no training),
    or with --practised-from its practised episodes from the option before it."""
    from retread.domains import get_domain
    from retread.domains.training import practise, reprobe
    from retread.stats import rate_with_interval

    dom = get_domain(domain)
    if practised_from is not None:
        if variant is not None or result_set:
            raise RetreadError("--practised-from practises the zoo's own options: drop --variant and --result-set")
        entry, runs = practise(dom, dom.spec(option).name, dom.spec(practised_from).name, episodes, seed=seed)
        console.print(f"{option}: {len(runs)} episodes practised from {practised_from}'s recorded ends in "
                      f"{entry.path / 'episodes.npz'}; success {_interval(rate_with_interval(runs.extras['success']))}")
        return
    entry, probes = reprobe(dom, dom.spec(option).name, episodes, variant=variant, seed=seed,  # spec(): did-you-mean
                            result_set=result_set)
    console.print(f"{variant or option}: {len(probes)} new probe episodes in {entry.path / 'episodes.npz'}; "
                  f"success {_interval(rate_with_interval(probes.extras['success']))}")
    if result_set:
        console.print(f"  result set re-recorded: success {_interval(entry.manifest['success_own_origin'])}")


@app.command("adapt", cls=RegistryHelp)
@validated
def adapt_cmd(
    upstream: str,
    downstream: str,
    method: str = typer.Option(..., help="{adapters}"),
    domain: str = DomainOpt,
    budget: int = typer.Option(DEFAULT_ADAPTATION_BUDGET, help="env steps the retraining may use"),
    seed: int = typer.Option(0),
    upstream_variant: Optional[str] = typer.Option(None, help="the adapted upstream entry the plan runs, by its name or "
                                                              "its id (`retread zoo list`): a downstream method chains from "
                                                              "it, a warm-starting upstream method (rm-support-finetune, "
                                                              "rm-suffix-finetune, rm-suffix-refit) continues it"),
    downstream_variant: Optional[str] = typer.Option(None, help="the adapted downstream entry the plan runs, by its name or "
                                                                "its id: rm-suffix-finetune and rm-suffix-refit train against it, a warm-starting "
                                                                "downstream method (origin-finetune, chain-finetune) starts from it"),
    after: Optional[str] = typer.Option(None, help="the plan context: the options (or adapted entries, by name or id) run before UPSTREAM in the plan, "
                                                   "comma-separated, e.g. reach,grasp,lift: the adapter trains from where "
                                                   "the plan really leaves them"),
    then: Optional[str] = typer.Option(None, help="the options (or adapted entries, by name or id) run after DOWNSTREAM in the plan, "
                                                  "comma-separated, e.g. place (rm-suffix-finetune, rm-suffix-refit: UPSTREAM is trained "
                                                  "to end where they all succeed)"),
    measure_episodes: int = typer.Option(DEFAULT_MEASURE_EPISODES, help="episodes to measure pair success before and after"),
    force: bool = typer.Option(False, help="publish even an adaptation that measures below the zoo entry it replaces"),
    target: float = typer.Option(DEFAULT_TARGET, help="the task success the plan is repaired for: rm-suffix-refit's bar "
                                                      "is this over how often the plan gets to UPSTREAM"),
):
    """Adapt the pair UPSTREAM -> DOWNSTREAM with METHOD (cached in the zoo)."""
    from retread.adaptation.adapters import context_path, get_adapter, parse_context
    from retread.adaptation.library import Library

    adapter = get_adapter(method)
    library = Library.of(domain)
    context = parse_context(library, after) if after else None
    rest = parse_context(library, then, "--then") if then else None
    result = adapter.adapt(library, upstream, downstream, budget, seed=seed, upstream_variant=upstream_variant,
                           context=context, measure_episodes=measure_episodes, force=force, progress=sys.stdout.isatty(),
                           then=rest, downstream_variant=downstream_variant, target=target)
    state = "converged" if result.converged else "NOT converged (kept as partial, never used as converged)"
    console.print(f"{result.variant} (id {result.entry.id}): {state}, {result.samples} samples{f' ({result.note})' if result.cached else ''}")
    for when in ("before", "after"):
        q = getattr(result, when)
        console.print(f"  {when:6s} predicted {_pct(q['predicted'])}  measured {_interval(q['measured'])}  ({q['verdict']})")
        if "suffix_measured" in q:
            console.print(f"  {'':6s} with {context_path(rest)} after it: measured {_interval(q['suffix_measured'])}")


@app.command("evaluate-option", cls=RegistryHelp)
@validated
def evaluate_option_cmd(
    option: str,
    domain: str = DomainOpt,
    episodes: int = typer.Option(200),
    seed: int = typer.Option(12345),
):
    """Success rate of a zoo option from its own origin sampler, with a 95% interval."""
    from retread.adaptation.library import Library
    from retread.skills.rollout import rollout
    from retread.stats import rate_with_interval

    library = Library.of(domain)
    loaded = library.option(option)
    env = library.domain.make_env(option)
    outcomes = [e.success for e in rollout(env, loaded.policy, episodes, seed)]
    env.close()
    console.print(f"{option} ({domain}) from its own origin: {_interval(rate_with_interval(outcomes))}")


@app.command("evaluate", cls=RegistryHelp)
@validated
def evaluate_cmd(
    task: str = typer.Argument(DEFAULT_TASK),
    domain: Optional[str] = TaskDomainOpt,
    variants: str = typer.Option("independent", help="the methods to evaluate, comma-separated: independent, auto (the plan-level repair `run --method auto` uses, from the zoo) and/or adaptation methods ({adapters})"),
    sets: int = typer.Option(DEFAULT_SETS, help="sets per sequence (the paper: 100)"),
    episodes_per_set: int = typer.Option(DEFAULT_EPISODES_PER_SET, help="episodes per set (the paper: 10)"),
    seed: int = typer.Option(0),
    ledger: Optional[Path] = typer.Option(None, help="SQLite ledger, resumed if it exists; default runs/<domain>/<task>-eval.sqlite"),
    backend: str = typer.Option("local", help="local (process pool) or ray"),
    workers: Optional[int] = typer.Option(None, help="worker processes (default: every core); 1 runs in-process"),
    address: Optional[str] = typer.Option(None, help="Ray cluster address for --backend ray (default: start a local Ray)"),
    budget: int = typer.Option(DEFAULT_ADAPTATION_BUDGET, help="env steps a missing adaptation may train for (with --train-missing)"),
    train_missing: bool = typer.Option(False, "--train-missing/--no-train-missing", help="train adaptations the zoo lacks instead of stopping"),
    csv_path: Optional[Path] = typer.Option(None, "--csv", help="also write the table as CSV"),
):
    """The paper's protocol: success of every contiguous sequence of TASK's plan, per method, over SETS x EPISODES."""
    from rich.progress import Progress

    from retread.experiments.evaluation.protocol import evaluate

    names = [v.strip() for v in variants.split(",") if v.strip()]
    with Progress(console=console, transient=True, disable=not console.is_terminal) as bar:
        job = bar.add_task(f"evaluating {task}", total=None)
        report = evaluate(task, domain, names, sets=sets, episodes_per_set=episodes_per_set, seed=seed, ledger=ledger,
                          backend=backend, workers=workers, address=address, budget=budget, train_missing=train_missing,
                          progress=lambda done, total: bar.update(job, completed=done, total=total), log=console.log)
    table = Table(title=f"{report.task} on {report.domain}: success per sequence, mean ± std over "
                        f"{report.n_sets()} sets × {report.episodes_per_set} episodes ({report.ran} sets run now)")
    table.add_column("sequence")
    for name in report.variants:
        table.add_column(name, justify="right")
    for sequence, by_method in report.table().items():
        cells = []
        for name in report.variants:
            r = by_method[name]
            cells.append(f"{_pct(r['mean'])} ± {_pct(r['std'])}" if r["n_sets"] else "-")
        table.add_row(sequence, *cells)
    console.print(table)
    for name in report.variants:
        adapted = {o: m["variant"] for o, m in report.models.get(name, {}).items() if m["variant"]}
        if adapted:
            console.print(f"{name}: " + ", ".join(f"{o} = {v}" for o, v in adapted.items()))
    if csv_path:
        console.print(f"wrote {report.to_csv(csv_path)}")


@app.command("plot", cls=RegistryHelp)
@validated
def plot_cmd(
    kind: str = typer.Argument(..., help="success (Fig. 9), samples (Fig. 10), sets (Figs. 6-8) or calibration"),
    domain: Optional[str] = TaskDomainOpt,
    task: str = typer.Option(DEFAULT_TASK, help="the task whose default ledger to read"),
    ledger: Optional[Path] = typer.Option(None, help="evaluation ledger (success, calibration); default runs/<domain>/<task>-eval.sqlite"),
    pair: Optional[tuple[str, str]] = typer.Option(None, "--pair", help="sets: UPSTREAM DOWNSTREAM, e.g. --pair reach grasp"),
    variant: Optional[str] = typer.Option(None, help="sets: an adapted zoo entry of either option to draw as well; "
                                                     "calibration: the evaluated method (default independent), e.g. auto"),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="PNG to write (the numbers go to a CSV beside it); default runs/<domain>/figures/"),
):
    """Write one of the paper's figures as PNG + CSV, from the ledger or the zoo."""
    from retread.adaptation.library import Library
    from retread.errors import choose
    from retread.experiments import figures
    from retread.experiments.evaluation.protocol import INDEPENDENT, default_ledger, load_report
    from retread.planning.htn import task_domain
    from retread.skills.zoo import short_id

    choose("plot", kind, ("success", "samples", "sets", "calibration"))
    library = Library.of(task_domain(task, domain))
    figures_dir = RUNS_DIR / library.domain.name / "figures"
    ledger = ledger or default_ledger(library.domain.name, task)
    if kind == "success":
        report = load_report(ledger)
        path = figures.success_bars(report, out or figures_dir / f"{report.task}-success.png")
    elif kind == "samples":
        path = figures.training_samples_bars(library, out or figures_dir / "training-samples.png")
    elif kind == "sets":
        if pair is None:
            raise RetreadError("plot sets needs the pair to draw: --pair UPSTREAM DOWNSTREAM (e.g. --pair reach grasp)")
        upstream, downstream = pair
        name = f"sets-{upstream}-{downstream}" + (f"-{short_id(library.variant_name(variant))}" if variant else "")
        path = figures.sets_scatter(library, upstream, downstream, out or figures_dir / f"{name}.png", variant=variant)
    else:
        from retread.planning.predict import predict

        evaluated = variant or INDEPENDENT
        report = load_report(ledger, variants=[evaluated])
        if not any(r["n_episodes"] for r in report.rows()):
            raise RetreadError(f"{ledger} has no complete set of the {evaluated} variant; run "
                               f"`retread evaluate {report.task} --domain {report.domain} --variants {evaluated}`")
        # the prediction of what was evaluated: the adapted entries the ledger recorded for the method
        adapted = {option: m["variant"] for option, m in report.models.get(evaluated, {}).items() if m["variant"]}
        prediction = predict(report.task, report.domain, variants=adapted or None)
        suffix = "" if evaluated == INDEPENDENT else f"-{evaluated}"
        path = figures.calibration(figures.calibration_points(prediction, report, evaluated),
                                   out or figures_dir / f"{report.task}-calibration{suffix}.png")
    console.print(f"wrote {path} and {path.with_suffix('.csv')}")


@zoo_app.command("list", cls=RegistryHelp)
@validated
def zoo_list_cmd(domain: Optional[str] = typer.Option(None, "--domain", "-d", help="{domains} (default: every domain)")):
    """List the trained options in the zoo."""
    from retread.domains import domain_names, get_domain
    from retread.skills.zoo import list_entries

    table = Table(title="retread zoo")
    for col in ("domain", "name", "id", "kind", "steps", "samples to conv.", "own-origin success"):
        table.add_column(col)
    for name in [domain] if domain else domain_names():
        for entry in list_entries(get_domain(name).zoo_dir):
            m = entry.manifest
            adapted_id = entry.id if m.get("kind") == "adapted" else ""
            table.add_row(name, entry.name, adapted_id, m.get("kind", "?"), str(m["steps"]), str(m.get("samples_to_convergence")),
                          _interval(m["success_own_origin"]))
    console.print(table)


# Typer >= 0.2x parses with its own copy of click (typer._click), older releases with the click package: the
# exceptions come from whichever module defines the BadParameter typer raises, so both are caught the same way.
_CLICK = sys.modules[typer.BadParameter.__module__]


def main(argv: list[str] | None = None) -> int:
    try:
        # not standalone, typer returns an exit code instead of raising it (Ctrl-C: 130), else the command's None
        code = app(args=argv, standalone_mode=False)
    except RetreadError as exc:
        return _fail(str(exc), 2)
    except getattr(_CLICK, "NoArgsIsHelpError", ()) as exc:  # a bare group: its help, not an error line
        exc.show()
        return exc.exit_code
    except _CLICK.ClickException as exc:  # a usage error (bad type, unknown option): exit 2, like ours
        ctx = getattr(exc, "ctx", None)
        hint = f" (see `{ctx.command_path} --help`)" if ctx is not None else ""
        return _fail(exc.format_message() + hint, exc.exit_code)
    except typer.Abort:
        return _fail("aborted", 1)
    return code if isinstance(code, int) else 0


def _fail(message: str, code: int) -> int:
    print(f"error: {message}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
