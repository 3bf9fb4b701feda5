"""The paper's evaluation protocol (Sec. V.C, Fig. 9): success of contiguous sequences of connected options.

For a task's plan (pick_place: reach, grasp, lift, carry, place) every contiguous
sub-sequence of two or more options is measured: reach-grasp, grasp-lift, ...,
reach-grasp-lift, ..., the whole plan. An episode starts from the first
option's origin set (an independent option: its own origin stager; an adapted
option: the states it was trained from) and succeeds when every option of the
sequence reaches TERM without a violation. Success is measured over ``sets``
sets of ``episodes_per_set`` episodes and reported per sequence and variant as
mean ± std over sets of the per-set success rate, plus a 95 % Wilson interval
over all episodes.

Work is shared: one run of the longest chain from each start option gives every
shorter sequence with that start as a prefix. The chain stops at the first
failure; the options after it count as not reached (:func:`prefix_success`).

Every episode is one row of an SQLite *ledger* keyed (variant, start, set,
episode), so a killed evaluation resumes where it stopped and nothing is
counted twice. The ledger remembers what it measured (schema and retread
versions, domain, task, plan, base seed, set size, and per row the zoo entries
and model hashes of the variant) and refuses to mix in anything else.

Backends: ``local`` (a process pool; ``workers=1`` runs in-process) and ``ray``
(the same task function as Ray tasks, retried if a worker is lost). One task is
one (variant, start, set); the driver is the only ledger writer.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import sqlite3
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass, field, replace
from importlib import metadata
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from retread.adaptation.adapters import ADAPTERS
from retread.adaptation.library import Library
from retread.errors import RetreadError, choose, validated
from retread.experiments.pool import default_workers, spawn_pool
from retread.planning import htn
from retread.planning.predict import initial_facts, make_oracle
from retread.skills.io import write_bytes_atomic
from retread.stats import wilson_interval

SCHEMA_VERSION = 1
INDEPENDENT = "independent"
AUTO = "auto"  # per pair, the repair `retread run --method auto` would choose
BACKENDS = ("local", "ray")
RAY_MAX_RETRIES = 2

Progress = Callable[[int, int], None]  # (sets done, sets to run)


def variant_names() -> tuple[str, ...]:
    """What can be evaluated: the independent options, auto's repair or an adapter's, built in or registered."""
    return (INDEPENDENT, AUTO, *ADAPTERS)


# --- seeds and prefixes (pure) -------------------------------------------------


def _name_code(name: str) -> int:
    """A name as an integer (its UTF-8 bytes): injective and the same in every process, unlike hash()."""
    return int.from_bytes(name.encode(), "big")


def episode_seed(base: int, variant: str, start: str, set_index: int, episode: int) -> int:
    """The seed of one episode, from (base seed, variant, start, set, episode) alone.

    Arithmetic on the names' bytes mixed by NumPy's SeedSequence: independent of
    the process, the worker and the order tasks run in, so the same command
    writes the same ledger.
    """
    entropy = [int(base) & (2**64 - 1), _name_code(variant), _name_code(start), int(set_index), int(episode)]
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


# --- variants: which zoo entry runs each option ------------------------------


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


def variant_mapping(library: Library, plan: Sequence[str], variant: str, *, budget: int = 50_000,
                    train_missing: bool = False, pairs=None, seed: int = 0, log=print) -> dict[str, str]:
    """option -> adapted zoo entry for ``variant`` (``independent``: none).

    The mapping is :func:`retread.adaptation.selection.repair`'s for the plan's
    pairs: cached adaptations are reused; a missing one is trained only with
    ``train_missing``, else the error names the ``retread adapt`` command.
    """
    from retread.adaptation.selection import repair

    choose("variant", variant, variant_names())
    if variant == INDEPENDENT:
        return {}
    pairs = pairs if pairs is not None else _pair_predictions(library, plan)
    fixes = repair(library, pairs, variant, budget, seed=seed, train=train_missing, log=log)
    if fixes.missing:
        raise RetreadError(
            f"variant {variant!r} needs adaptations that are not in {library.root / 'adapted'}: "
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


# --- the task one worker runs ------------------------------------------------


@dataclass(frozen=True)
class SetTask:
    """One (variant, start, set): run the chain from ``start`` for the listed (episode, seed)."""

    domain: str
    zoo: str | None
    variant: str
    start: str
    set_index: int
    chain: tuple[tuple[str, str | None, str], ...]  # (option, adapted variant or None, model sha256)
    episodes: tuple[tuple[int, int], ...]  # (episode index, seed)
    single_thread: bool = False


@dataclass
class _WorkerState:
    library: Library
    runner: object
    policies: dict = field(default_factory=dict)
    starts: dict = field(default_factory=dict)


_WORKERS: dict[tuple[str, str | None], _WorkerState] = {}


def _worker_state(domain: str, zoo: str | None, single_thread: bool) -> _WorkerState:
    """This process's library, simulator and loaded policies, built once and reused by every set it runs."""
    key = (domain, zoo)
    if key not in _WORKERS:
        if single_thread:
            import torch

            torch.set_num_threads(1)  # one process per core: threads inside would only fight
        from retread.domains.chain import ChainRunner

        library = Library.of(domain, zoo=Path(zoo) if zoo else None)
        _WORKERS[key] = _WorkerState(library, ChainRunner(library.domain, library.domain.option_names))
    return _WORKERS[key]


def _close_workers() -> None:
    while _WORKERS:
        _, state = _WORKERS.popitem()
        state.runner.close()


def _policy(state: _WorkerState, option: str, variant: str | None, sha: str):
    key = (option, variant, sha)
    if key not in state.policies:
        loaded = state.library.option(option, variant)
        found = loaded.source["files"]["model.zip"]
        if found != sha:
            raise RetreadError(
                f"zoo entry {state.library.entry_path(option, variant)} changed while evaluating "
                f"(model {found[:12]}, the ledger expects {sha[:12]}): refused, not mixed; evaluate again once the zoo is stable"
            )
        state.policies[key] = loaded.policy
    return state.policies[key]


def _start(state: _WorkerState, option: str, variant: str | None):
    from retread.domains.base import OwnOrigin, StatePool

    if variant is None:
        return OwnOrigin()
    if (option, variant) not in state.starts:
        # an adapted option starts from where it was trained from: its origin set
        state.starts[(option, variant)] = StatePool(state.library.record(option, variant).origin.states)
    return state.starts[(option, variant)]


def run_set(task: SetTask) -> list[dict]:
    """Run one set; returns one ledger row (as a dict) per episode. Used by every backend."""
    state = _worker_state(task.domain, task.zoo, task.single_thread)
    options = [(option, _policy(state, option, variant, sha)) for option, variant, sha in task.chain]
    start = _start(state, task.chain[0][0], task.chain[0][1])
    rows = []
    for episode, seed in task.episodes:
        outcome = state.runner.run(options, seed=seed, start=start)
        steps = [{"option": s.option, "success": bool(s.success), "reason": s.reason, "steps": int(s.steps)} for s in outcome.steps]
        rows.append({"variant": task.variant, "start": task.start, "set_index": task.set_index, "episode": episode,
                     "seed": seed, "steps": steps, "total_steps": sum(s["steps"] for s in steps)})
    return rows


# --- the ledger ----------------------------------------------------------------


def retread_version() -> str:
    try:
        return metadata.version("retread")
    except metadata.PackageNotFoundError:
        return "unknown"


_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS episodes (
    variant     TEXT    NOT NULL,
    start       TEXT    NOT NULL,  -- first option of the chain (option@position if the plan repeats it)
    set_index   INTEGER NOT NULL,
    episode     INTEGER NOT NULL,
    seed        INTEGER NOT NULL,
    outcome     TEXT    NOT NULL,  -- JSON [{option, success, reason, steps}], up to the first failure
    total_steps INTEGER NOT NULL,
    models      TEXT    NOT NULL,  -- JSON {option: {entry, variant, sha256}} of the variant
    PRIMARY KEY (variant, start, set_index, episode)
);
"""


LOCK_TIMEOUT_S = 5.0  # how long a write waits for another process writing the same ledger
_META_KEYS = ("domain", "task", "plan", "episodes_per_set")  # what a report reads from the meta table


def _ledger_problem(path: Path, exc: Exception) -> str:
    """sqlite3's error on ``path`` as what went wrong and the fix."""
    text = str(exc)
    if "locked" in text or "busy" in text:
        return f"ledger {path} is locked by another process (another `retread evaluate` writing it?); wait for it or pass another --ledger"
    if "not a database" in text or "malformed" in text:
        return f"{path} is not an evaluation ledger (corrupt, or another kind of file); move it away or pass another --ledger"
    if isinstance(exc, sqlite3.OperationalError) and any(w in text for w in ("readonly", "unable to open", "disk I/O", "permission")):
        return f"cannot write ledger {path} ({text}); make the file and its folder writable or pass another --ledger"
    return (f"{path} does not have this retread's ledger schema ({exc.__class__.__name__}: {text}): refused, not mixed; "
            "evaluate into a new ledger path (--ledger NEW.sqlite)")


def _translated(method):
    """A ledger method whose SQLite (and stored-JSON) errors come out as one line naming the ledger and the fix."""
    @functools.wraps(method)
    def translated(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except (sqlite3.Error, json.JSONDecodeError) as exc:
            raise RetreadError(_ledger_problem(self.path, exc)) from None
    return translated


class Ledger:
    """One SQLite file, one row per episode; the evaluation's only writer is the driver process."""

    def __init__(self, path: Path, meta: Mapping[str, object] | None = None, *, create_folder: bool = False):
        """Open (with ``meta``: for writing, creating it if needed, and refusing one whose stored meta differs;
        without: read-only). ``create_folder`` makes a missing folder (for the default path; a path the user
        gave is taken as given)."""
        self.path = Path(path)
        if meta is None and not self.path.exists():
            raise RetreadError(f"no evaluation ledger at {self.path}; write one with `retread evaluate`")
        if self.path.is_dir():
            raise RetreadError(f"{self.path} is a folder, not an evaluation ledger; pass a file path (--ledger FOLDER/NAME.sqlite)")
        if not self.path.parent.is_dir():
            if not create_folder:
                raise RetreadError(f"the folder of ledger {self.path} does not exist; create it or pass another --ledger")
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._connect(meta is None)
        try:
            self._open(meta)
        except BaseException:
            self.db.close()
            raise

    @_translated
    def _connect(self, read_only: bool) -> None:
        # read-only for reports (plot, load_report): reading a ledger never changes it
        target = f"{self.path.resolve().as_uri()}?mode=ro" if read_only else str(self.path)
        self.db = sqlite3.connect(target, uri=read_only, timeout=LOCK_TIMEOUT_S)

    @_translated
    def _open(self, meta):
        tables = {r[0] for r in self.db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if tables and "meta" not in tables:
            raise RetreadError(f"{self.path} is not a retread evaluation ledger (no meta table): refused, not mixed; "
                               "evaluate into a new ledger path (--ledger)")
        if not tables:
            if meta is None:
                raise RetreadError(f"{self.path} is an empty file, not an evaluation ledger")
            self.db.executescript(_SCHEMA)
            stored = {"schema_version": SCHEMA_VERSION, "retread_version": retread_version(), **meta}
            self.db.executemany("INSERT INTO meta VALUES (?, ?)", [(k, json.dumps(v)) for k, v in stored.items()])
            self.db.commit()
        self.meta = {k: json.loads(v) for k, v in self.db.execute("SELECT key, value FROM meta")}
        if self.meta.get("schema_version") != SCHEMA_VERSION or not all(k in self.meta for k in _META_KEYS):
            raise RetreadError(f"{self.path} has ledger schema version {self.meta.get('schema_version')!r}, this retread "
                               f"writes version {SCHEMA_VERSION}: refused, not mixed; evaluate into a new ledger path (--ledger)")
        if meta is None:
            return
        wanted = {"retread_version": retread_version(), **meta}
        for key, value in wanted.items():
            if self.meta.get(key) != json.loads(json.dumps(value)):
                raise RetreadError(
                    f"{self.path} was written for {key} {self.meta.get(key)!r}, this evaluation is for {value!r}: "
                    "refused, not mixed; evaluate into a new ledger path (--ledger NEW.sqlite)"
                )

    @_translated
    def check_models(self, variant: str, models: Mapping) -> None:
        """Refuse if rows of ``variant`` were measured with other zoo models than ``models``."""
        want = json.loads(json.dumps(models))
        for (stored,) in self.db.execute("SELECT DISTINCT models FROM episodes WHERE variant = ?", (variant,)):
            stored = json.loads(stored)
            if stored != want:
                changed = [f"{o}: {stored.get(o, {}).get('entry')} {str(stored.get(o, {}).get('sha256'))[:12]} -> "
                           f"{want.get(o, {}).get('entry')} {str(want.get(o, {}).get('sha256'))[:12]}"
                           for o in sorted(set(stored) | set(want)) if stored.get(o) != want.get(o)]
                raise RetreadError(
                    f"the zoo models of variant {variant!r} changed since {self.path} was written ({'; '.join(changed)}): "
                    "refused, not mixed; evaluate into a new ledger path (--ledger NEW.sqlite)"
                )

    @_translated
    def keys(self, variant: str) -> set[tuple[str, int, int]]:
        return {tuple(r) for r in self.db.execute("SELECT start, set_index, episode FROM episodes WHERE variant = ?", (variant,))}

    @_translated
    def write(self, rows: Iterable[dict], models: Mapping) -> int:
        """Insert one set's rows (keys already present are kept, never doubled) and commit; returns rows added."""
        encoded = json.dumps(models, sort_keys=True)
        before = self.db.total_changes
        self.db.executemany(
            "INSERT OR IGNORE INTO episodes VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            [(r["variant"], r["start"], r["set_index"], r["episode"], r["seed"], json.dumps(r["steps"]), r["total_steps"], encoded)
             for r in rows],
        )
        self.db.commit()
        return self.db.total_changes - before

    @_translated
    def rows(self, variants: Sequence[str] | None = None) -> list[dict]:
        query = "SELECT variant, start, set_index, episode, seed, outcome, total_steps, models FROM episodes"
        args: tuple = ()
        if variants is not None:
            query += f" WHERE variant IN ({', '.join('?' * len(variants))})"
            args = tuple(variants)
        query += " ORDER BY variant, start, set_index, episode"
        return [{"variant": v, "start": s, "set_index": i, "episode": e, "seed": seed, "steps": json.loads(o),
                 "total_steps": t, "models": json.loads(m)}
                for v, s, i, e, seed, o, t, m in self.db.execute(query, args)]

    @_translated
    def count(self) -> int:
        return self.db.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]

    def close(self) -> None:
        self.db.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --- the report ------------------------------------------------------------------


@dataclass
class EvaluationReport:
    """Per (variant, sequence): mean ± std over sets of the per-set success rate, and a Wilson interval."""

    task: str
    domain: str
    plan: list[str]
    episodes_per_set: int
    variants: list[str]
    # (variant, start position) -> set index -> per-episode prefix successes (k = 1 .. len(plan) - start)
    outcomes: dict[tuple[str, int], dict[int, list[list[bool]]]]
    models: dict[str, dict] = field(default_factory=dict)  # variant -> option -> {entry, variant, sha256}
    ran: int = 0  # sets run by the call that made this report (0: read from the ledger)
    wall_time_s: float = 0.0

    @property
    def sequences(self) -> list[tuple[int, int]]:
        return contiguous_sequences(self.plan)

    def rows(self) -> list[dict]:
        out = []
        for variant in self.variants:
            for start, length in self.sequences:
                sets = self.outcomes.get((variant, start), {})
                per_set = [float(np.mean([ep[length - 1] for ep in eps])) for _, eps in sorted(sets.items()) if eps]
                successes = sum(ep[length - 1] for eps in sets.values() for ep in eps)
                trials = sum(len(eps) for eps in sets.values())
                low, high = wilson_interval(int(successes), int(trials))
                out.append({
                    "variant": variant,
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
        """sequence label -> variant -> row (sequences ordered by length, then start)."""
        table: dict[str, dict[str, dict]] = {}
        for row in self.rows():
            table.setdefault(row["sequence"], {})[row["variant"]] = row
        return table

    def row(self, variant: str, sequence: str) -> dict:
        return self.table()[sequence][variant]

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
        for sequence, by_variant in self.table().items():
            cells = [f"{100 * r['mean']:6.1f} ± {100 * r['std']:5.1f}%" if r["n_sets"] else f"{'-':>16s}"
                     for r in (by_variant[v] for v in self.variants)]
            lines.append(f"{sequence:{width}s}  " + "  ".join(cells))
        return "\n".join(lines)


def _report(ledger: Ledger, variants: Sequence[str] | None, sets: int | None) -> EvaluationReport:
    meta = ledger.meta
    plan = list(meta["plan"])
    labels = start_labels(plan)
    position = {label: i for i, label in enumerate(labels)}
    per_set = int(meta["episodes_per_set"])
    rows = ledger.rows(variants)
    found = list(dict.fromkeys(r["variant"] for r in rows))
    variants = list(variants) if variants is not None else found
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
    return EvaluationReport(meta["task"], meta["domain"], plan, per_set, variants, outcomes, models)


def load_report(ledger: Path, variants: Sequence[str] | None = None, sets: int | None = None) -> EvaluationReport:
    """Aggregate an existing ledger (complete sets only) without running anything."""
    with Ledger(Path(ledger)) as book:
        return _report(book, variants, sets)


# --- backends ------------------------------------------------------------------


def _run_local(tasks: list[SetTask], workers: int, on_result: Callable[[list[dict]], None]) -> None:
    if workers <= 1 or len(tasks) <= 1:
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # batch-1 inference of small MLPs: threads only add overhead (restored below)
        try:
            for task in tasks:
                on_result(run_set(replace(task, single_thread=False)))
        finally:
            torch.set_num_threads(threads)
            _close_workers()
        return
    with spawn_pool(min(workers, len(tasks))) as pool:
        pending = {pool.submit(run_set, task) for task in tasks}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    on_result(future.result())
        except BaseException:
            for future in pending:
                future.cancel()
            raise


def _run_ray(tasks: list[SetTask], workers: int, address: str | None, on_result: Callable[[list[dict]], None],
             work: Callable[[SetTask], list[dict]] = run_set) -> None:
    try:
        import ray
    except ImportError:
        raise RetreadError("the ray backend needs Ray, which is not installed: pip install 'retread[ray]'") from None
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address)
        else:
            ray.init(num_cpus=workers)
    try:
        # max_retries: a lost worker (crash, preempted node) loses only its set, which Ray runs again
        remote = ray.remote(num_cpus=1, max_retries=RAY_MAX_RETRIES)(work)
        pending = [remote.remote(task) for task in tasks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    rows = ray.get(ref)
                except ray.exceptions.RayTaskError as exc:
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, RetreadError):
                        raise RetreadError(str(cause)) from None
                    raise
                on_result(rows)
    finally:
        if started:
            ray.shutdown()


# --- the entry point ---------------------------------------------------------------


@validated
def evaluate(
    task: str = "pick_place",
    domain: str | None = None,
    variants: Sequence[str] = (INDEPENDENT,),
    sets: int = 100,
    episodes_per_set: int = 10,
    seed: int = 0,
    ledger: Path | str | None = None,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    budget: int = 50_000,
    train_missing: bool = False,
    progress: Progress | None = None,
    *,
    chain: Sequence[str] | None = None,
    zoo: Path | None = None,
    log: Callable[[str], None] = print,
) -> EvaluationReport:
    """Measure every contiguous sequence (length >= 2) of ``task``'s plan for each variant; see the module doc.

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
    for variant in variants:
        choose("variant", variant, variant_names())
    workers = workers if workers is not None else default_workers()
    library = Library.of(htn.task_domain(task, domain), zoo=zoo)
    plan = _plan(task, chain)
    labels = start_labels(plan)
    default_ledger = ledger is None
    ledger = Path("runs") / library.domain.name / f"{task}-eval.sqlite" if default_ledger else Path(ledger)

    pairs = None
    models: dict[str, dict] = {}
    mappings: dict[str, dict[str, str]] = {}
    for variant in variants:
        if variant != INDEPENDENT and pairs is None:
            pairs = _pair_predictions(library, plan)
        mappings[variant] = variant_mapping(library, plan, variant, budget=budget, train_missing=train_missing, pairs=pairs, log=log)
        models[variant] = model_table(library, plan, mappings[variant])

    meta = {"domain": library.domain.name, "task": task, "plan": plan, "seed": int(seed), "episodes_per_set": int(episodes_per_set)}
    t0 = time.perf_counter()
    with Ledger(ledger, meta, create_folder=default_ledger) as book:
        tasks = []
        for variant in variants:
            book.check_models(variant, models[variant])
            have = book.keys(variant)
            for position in range(len(plan) - 1):
                chain_spec = tuple((o, mappings[variant].get(o), models[variant][o]["sha256"]) for o in plan[position:])
                for set_index in range(sets):
                    todo = tuple((e, episode_seed(seed, variant, labels[position], set_index, e))
                                 for e in range(episodes_per_set) if (labels[position], set_index, e) not in have)
                    if todo:
                        tasks.append(SetTask(library.domain.name, None if zoo is None else str(Path(zoo).resolve()), variant,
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
            if backend == "ray":
                _run_ray(tasks, workers, address, on_result)
            else:
                _run_local(tasks, workers, on_result)
        report = _report(book, variants, sets)
    report.models = {v: models[v] for v in variants}
    report.ran = len(tasks)
    report.wall_time_s = time.perf_counter() - t0
    return report
