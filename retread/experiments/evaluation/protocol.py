"""The paper's evaluation protocol (Sec. V.C, Fig. 9): success of contiguous sequences of connected options.

For a task's plan (pick_place: reach, grasp, lift, carry, place) every contiguous
sub-sequence of two or more options is measured: reach-grasp, grasp-lift, ...,
reach-grasp-lift, ..., the whole plan. An episode starts from the first
option's origin set (an independent option: its own origin stager; an adapted
option: the states it was trained from) and succeeds when every option of the
sequence reaches TERM without a violation. Success is measured over ``sets``
sets of ``episodes_per_set`` episodes and reported per sequence and method as
mean ± std over sets of the per-set success rate, plus a 95 % Wilson interval
over all episodes. A method is ``independent`` (the zoo's own options), ``auto``
or an adapter: what runs each option (its zoo variant) is the repair that method
makes. The CLI's ``--variants``, ``evaluate(variants=...)``, the report's
``variants`` and the ledger's ``variant`` column name the evaluated methods so.

Work is shared: one run of the longest chain from each start option gives every
shorter sequence with that start as a prefix. The chain stops at the first
failure; the options after it count as not reached (:func:`prefix_success`).

What each episode was is kept in the ledger (:mod:`~retread.experiments.evaluation.ledger`), which a killed
evaluation resumes from; the sets run on a backend (:mod:`~retread.experiments.evaluation.backends`).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from retread.adaptation.adapters import ADAPTERS
from retread.adaptation.library import Library
from retread.defaults import (
    DEFAULT_ADAPTATION_BUDGET,
    DEFAULT_EPISODES_PER_SET,
    DEFAULT_SETS,
    DEFAULT_TASK,
    RUNS_DIR,
)
from retread.errors import RetreadError, choose, validated
from retread.experiments.evaluation.backends import BACKENDS, SetTask, run_sets
from retread.experiments.evaluation.ledger import Ledger
from retread.experiments.pool import default_workers
from retread.planning import htn
from retread.planning.predict import initial_facts, make_oracle
from retread.skills.io import write_bytes_atomic
from retread.stats import wilson_interval

INDEPENDENT = "independent"
AUTO = "auto"  # per pair, the repair `retread run --method auto` would choose

Progress = Callable[[int, int], None]  # (sets done, sets to run)


def evaluation_methods() -> tuple[str, ...]:
    """What can be evaluated: the independent options, auto's repair or an adapter's, built in or registered."""
    return (INDEPENDENT, AUTO, *ADAPTERS)


# --- seeds and prefixes (pure) -------------------------------------------------


def _name_code(name: str) -> int:
    """A name as an integer (its UTF-8 bytes): injective and the same in every process, unlike hash()."""
    return int.from_bytes(name.encode(), "big")


def episode_seed(base: int, method: str, start: str, set_index: int, episode: int) -> int:
    """The seed of one episode, from (base seed, method, start, set, episode) alone.

    Arithmetic on the names' bytes mixed by NumPy's SeedSequence: independent of
    the process, the worker and the order tasks run in, so the same command
    writes the same ledger.
    """
    entropy = [int(base) & (2**64 - 1), _name_code(method), _name_code(start), int(set_index), int(episode)]
    return int(np.random.SeedSequence(entropy).generate_state(1, dtype=np.uint32)[0])


def prefix_success(steps: Sequence[Mapping], length: int) -> list[bool]:
    """``ok[k - 1]``: did the first k options of the chain all succeed? (k = 1 .. length)

    ``steps`` are the recorded per-option outcomes of one chain run, which stops
    at the first failure: options after it were not reached and count as failed.
    """
    ok, alive = [], True
    for k in range(length):
        alive = alive and k < len(steps) and bool(steps[k]["success"])
        ok.append(alive)
    return ok


def sequence_label(options: Sequence[str]) -> str:
    return "-".join(options)


def contiguous_sequences(plan: Sequence[str], min_length: int = 2) -> list[tuple[int, int]]:
    """(start position, length) of every contiguous sub-sequence, ordered by length, then start."""
    n = len(plan)
    return [(i, k) for k in range(min_length, n + 1) for i in range(n - k + 1)]


def start_labels(plan: Sequence[str]) -> list[str]:
    """How a start position is named in the ledger: the option, or option@position if the plan repeats it."""
    return [name if plan.count(name) == 1 else f"{name}@{i}" for i, name in enumerate(plan)]


# --- methods: which zoo variant runs each option ---------------------------------


def _plan(task: str, chain: Sequence[str] | None) -> list[str]:
    if chain is not None:
        chain = list(chain)
        if len(chain) < 2:
            raise RetreadError(f"a chain to evaluate needs at least two options, got {chain}")
        return chain
    options = [step.option for step in htn.plan(task, initial_facts(task))]
    if len(options) < 2:
        raise RetreadError(f"the plan of {task!r} has {len(options)} option(s): there is no sequence of two or more to evaluate")
    return options


def _pair_predictions(library: Library, plan: Sequence[str]):
    """The oracle's verdict on every adjacent pair of the plan, for the independent options."""
    oracle = make_oracle(library)
    records = [library.record(option) for option in plan]
    return [oracle.pair(a, b) for a, b in zip(records, records[1:])]


def method_variants(library: Library, plan: Sequence[str], method: str, *,
                    budget: int = DEFAULT_ADAPTATION_BUDGET,
                    train_missing: bool = False, pairs=None, seed: int = 0, log=print) -> dict[str, str]:
    """option -> the adapted zoo variant ``method`` runs it with (``independent``: none).

    The mapping is :func:`retread.adaptation.selection.repair`'s for the plan's
    pairs: cached adaptations are reused; a missing one is trained only with
    ``train_missing``, else the error names the ``retread adapt`` command.
    """
    from retread.adaptation.selection import repair

    choose("variant", method, evaluation_methods())
    if method == INDEPENDENT:
        return {}
    pairs = pairs if pairs is not None else _pair_predictions(library, plan)
    fixes = repair(library, pairs, method, budget, seed=seed, train=train_missing, log=log)
    if fixes.missing:
        raise RetreadError(
            f"variant {method!r} needs adaptations that are not in {library.root / 'adapted'}: "
            + "; ".join(f"`{c}`" for c in fixes.missing)
            + " (or evaluate with --train-missing to train them first)"
        )
    return dict(fixes.variants)


def model_table(library: Library, plan: Sequence[str], mapping: Mapping[str, str]) -> dict[str, dict]:
    """option -> {"entry": zoo entry name, "variant": adapted name or None, "sha256": of its model.zip}."""
    table = {}
    for option in dict.fromkeys(plan):
        variant = mapping.get(option)
        entry = library.entry(option, variant)
        table[option] = {"entry": entry.name, "variant": variant, "sha256": entry.manifest["files"]["model.zip"]}
    return table


# --- the report ------------------------------------------------------------------


@dataclass
class EvaluationReport:
    """Per (method, sequence): mean ± std over sets of the per-set success rate, and a Wilson interval."""

    task: str
    domain: str
    plan: list[str]
    episodes_per_set: int
    variants: list[str]  # the evaluated methods (see the module doc)
    # (method, start position) -> set index -> per-episode prefix successes (k = 1 .. len(plan) - start)
    outcomes: dict[tuple[str, int], dict[int, list[list[bool]]]]
    models: dict[str, dict] = field(default_factory=dict)  # method -> option -> {entry, variant, sha256}
    ran: int = 0  # sets run by the call that made this report (0: read from the ledger)
    wall_time_s: float = 0.0

    @property
    def sequences(self) -> list[tuple[int, int]]:
        return contiguous_sequences(self.plan)

    def rows(self) -> list[dict]:
        out = []
        for method in self.variants:
            for start, length in self.sequences:
                sets = self.outcomes.get((method, start), {})
                per_set = [float(np.mean([ep[length - 1] for ep in eps])) for _, eps in sorted(sets.items()) if eps]
                successes = sum(ep[length - 1] for eps in sets.values() for ep in eps)
                trials = sum(len(eps) for eps in sets.values())
                low, high = wilson_interval(int(successes), int(trials))
                out.append({
                    "variant": method,
                    "sequence": sequence_label(self.plan[start:start + length]),
                    "start": self.plan[start],
                    "length": length,
                    "mean": float(np.mean(per_set)) if per_set else float("nan"),
                    "std": float(np.std(per_set, ddof=1)) if len(per_set) > 1 else 0.0,
                    "n_sets": len(per_set),
                    "n_episodes": int(trials),
                    "successes": int(successes),
                    "wilson_low": low,
                    "wilson_high": high,
                })
        return out

    def table(self) -> dict[str, dict[str, dict]]:
        """sequence label -> method -> row (sequences ordered by length, then start)."""
        table: dict[str, dict[str, dict]] = {}
        for row in self.rows():
            table.setdefault(row["sequence"], {})[row["variant"]] = row
        return table

    def row(self, method: str, sequence: str) -> dict:
        return self.table()[sequence][method]

    def n_sets(self) -> int:
        return max((len(sets) for sets in self.outcomes.values()), default=0)

    def to_csv(self, path: Path) -> Path:
        path = Path(path)
        rows = self.rows()
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=list(rows[0]) if rows else ["variant", "sequence"])
        writer.writeheader()
        writer.writerows(rows)
        try:
            write_bytes_atomic(path, text.getvalue().encode())
        except OSError as exc:
            raise RetreadError(f"cannot write {path} ({exc.strerror or exc}); pass another --csv path") from None
        return path

    def __str__(self) -> str:
        width = max(len(s) for s in self.table()) if self.table() else 8
        lines = [f"{'sequence':{width}s}  " + "  ".join(f"{v:>16s}" for v in self.variants)]
        for sequence, by_method in self.table().items():
            cells = [f"{100 * r['mean']:6.1f} ± {100 * r['std']:5.1f}%" if r["n_sets"] else f"{'-':>16s}"
                     for r in (by_method[m] for m in self.variants)]
            lines.append(f"{sequence:{width}s}  " + "  ".join(cells))
        return "\n".join(lines)


def _report(ledger: Ledger, methods: Sequence[str] | None, sets: int | None) -> EvaluationReport:
    meta = ledger.meta
    plan = list(meta["plan"])
    labels = start_labels(plan)
    position = {label: i for i, label in enumerate(labels)}
    per_set = int(meta["episodes_per_set"])
    rows = ledger.rows(methods)
    found = list(dict.fromkeys(r["variant"] for r in rows))
    methods = list(methods) if methods is not None else found
    outcomes: dict[tuple[str, int], dict[int, list[list[bool]]]] = {}
    models: dict[str, dict] = {}
    for r in rows:
        if sets is not None and r["set_index"] >= sets:
            continue
        start = position[r["start"]]
        outcomes.setdefault((r["variant"], start), {}).setdefault(r["set_index"], []).append(
            prefix_success(r["steps"], len(plan) - start))
        models[r["variant"]] = r["models"]
    for sets_of in outcomes.values():  # a set counts once it is complete
        for index in [i for i, eps in sets_of.items() if len(eps) < per_set]:
            del sets_of[index]
    return EvaluationReport(meta["task"], meta["domain"], plan, per_set, methods, outcomes, models)


def default_ledger(domain: str, task: str) -> Path:
    """Where ``evaluate`` records ``task`` on ``domain`` unless told otherwise, and where ``plot`` reads it."""
    return RUNS_DIR / domain / f"{task}-eval.sqlite"


def load_report(ledger: Path, variants: Sequence[str] | None = None, sets: int | None = None) -> EvaluationReport:
    """Aggregate an existing ledger (complete sets only) without running anything."""
    with Ledger(Path(ledger)) as book:
        return _report(book, variants, sets)


# --- the entry point ---------------------------------------------------------------


@validated
def evaluate(
    task: str = DEFAULT_TASK,
    domain: str | None = None,
    variants: Sequence[str] = (INDEPENDENT,),
    sets: int = DEFAULT_SETS,
    episodes_per_set: int = DEFAULT_EPISODES_PER_SET,
    seed: int = 0,
    ledger: Path | str | None = None,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    budget: int = DEFAULT_ADAPTATION_BUDGET,
    train_missing: bool = False,
    progress: Progress | None = None,
    *,
    chain: Sequence[str] | None = None,
    zoo: Path | None = None,
    log: Callable[[str], None] = print,
) -> EvaluationReport:
    """Measure every contiguous sequence (length >= 2) of ``task``'s plan for each method of ``variants``; see the
    module doc.

    ``ledger`` (default ``runs/<domain>/<task>-eval.sqlite``) is resumed: only
    the episodes it lacks run. ``chain`` evaluates these options instead of the
    task's plan; ``zoo`` reads another zoo folder than the shipped one.
    """
    import time

    choose("backend", backend, BACKENDS)
    if isinstance(variants, str) or not isinstance(variants, Sequence):
        raise RetreadError(f"variants must be a list of names, e.g. ['independent', 'origin']; got {variants!r}")
    variants = list(dict.fromkeys(variants))
    if not variants:
        raise RetreadError("no variant to evaluate; pass e.g. --variants independent,origin")
    for method in variants:
        choose("variant", method, evaluation_methods())
    workers = workers if workers is not None else default_workers()
    library = Library.of(htn.task_domain(task, domain), zoo=zoo)
    plan = _plan(task, chain)
    labels = start_labels(plan)
    default_ledger_path = ledger is None
    ledger = default_ledger(library.domain.name, task) if default_ledger_path else Path(ledger)

    pairs = None
    models: dict[str, dict] = {}
    mappings: dict[str, dict[str, str]] = {}
    for method in variants:
        if method != INDEPENDENT and pairs is None:
            pairs = _pair_predictions(library, plan)
        mappings[method] = method_variants(library, plan, method, budget=budget, train_missing=train_missing, pairs=pairs, log=log)
        models[method] = model_table(library, plan, mappings[method])

    meta = {"domain": library.domain.name, "task": task, "plan": plan, "seed": int(seed), "episodes_per_set": int(episodes_per_set)}
    t0 = time.perf_counter()
    with Ledger(ledger, meta, create_folder=default_ledger_path) as book:
        tasks = []
        for method in variants:
            book.check_models(method, models[method])
            have = book.keys(method)
            for position in range(len(plan) - 1):
                chain_spec = tuple((o, mappings[method].get(o), models[method][o]["sha256"]) for o in plan[position:])
                for set_index in range(sets):
                    todo = tuple((e, episode_seed(seed, method, labels[position], set_index, e))
                                 for e in range(episodes_per_set) if (labels[position], set_index, e) not in have)
                    if todo:
                        tasks.append(SetTask(library.domain.name, None if zoo is None else str(Path(zoo).resolve()), method,
                                             labels[position], set_index, chain_spec, todo,
                                             single_thread=backend == "ray" or workers > 1))
        done = 0

        def on_result(rows: list[dict]) -> None:
            nonlocal done
            book.write(rows, models[rows[0]["variant"]] if rows else {})
            done += 1
            if progress:
                progress(done, len(tasks))

        if progress:
            progress(0, len(tasks))
        if tasks:
            run_sets(tasks, backend, workers, address, on_result)
        report = _report(book, variants, sets)
    report.models = {v: models[v] for v in variants}
    report.ran = len(tasks)
    report.wall_time_s = time.perf_counter() - t0
    return report
