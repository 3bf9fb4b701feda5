"""The evaluation ledger: the on-disk record of every finished episode, which a killed evaluation resumes from.

Every episode is one row of an SQLite file keyed (variant, start, set, episode), where the ``variant`` column holds
the evaluated method, so a resumed evaluation runs only what is missing and nothing is counted twice. The ledger
remembers what it measured (schema and retread versions, domain, task, plan, base seed, set size, and per row the
zoo entries and model hashes the method ran) and refuses to mix in anything else. The driver process is its only
writer.
"""

from __future__ import annotations

import functools
import json
import sqlite3
from importlib import metadata
from pathlib import Path
from typing import Iterable, Mapping, Sequence

from retread.errors import RetreadError

SCHEMA_VERSION = 1


def retread_version() -> str:
    try:
        return metadata.version("retread")
    except metadata.PackageNotFoundError:
        return "unknown"


_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS episodes (
    variant     TEXT    NOT NULL,  -- the evaluated method: independent, auto or an adapter
    start       TEXT    NOT NULL,  -- first option of the chain (option@position if the plan repeats it)
    set_index   INTEGER NOT NULL,
    episode     INTEGER NOT NULL,
    seed        INTEGER NOT NULL,
    outcome     TEXT    NOT NULL,  -- JSON [{option, success, reason, steps}], up to the first failure
    total_steps INTEGER NOT NULL,
    models      TEXT    NOT NULL,  -- JSON {option: {entry, variant, sha256}} the method ran (variant: the zoo's)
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
    def check_models(self, method: str, models: Mapping) -> None:
        """Refuse if rows of ``method`` were measured with other zoo models than ``models``."""
        want = json.loads(json.dumps(models))
        for (stored,) in self.db.execute("SELECT DISTINCT models FROM episodes WHERE variant = ?", (method,)):
            stored = json.loads(stored)
            if stored != want:
                changed = [f"{o}: {stored.get(o, {}).get('entry')} {str(stored.get(o, {}).get('sha256'))[:12]} -> "
                           f"{want.get(o, {}).get('entry')} {str(want.get(o, {}).get('sha256'))[:12]}"
                           for o in sorted(set(stored) | set(want)) if stored.get(o) != want.get(o)]
                raise RetreadError(
                    f"the zoo models of variant {method!r} changed since {self.path} was written ({'; '.join(changed)}): "
                    "refused, not mixed; evaluate into a new ledger path (--ledger NEW.sqlite)"
                )

    @_translated
    def keys(self, method: str) -> set[tuple[str, int, int]]:
        return {tuple(r) for r in self.db.execute("SELECT start, set_index, episode FROM episodes WHERE variant = ?", (method,))}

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
    def rows(self, methods: Sequence[str] | None = None) -> list[dict]:
        query = "SELECT variant, start, set_index, episode, seed, outcome, total_steps, models FROM episodes"
        args: tuple = ()
        if methods is not None:
            query += f" WHERE variant IN ({', '.join('?' * len(methods))})"
            args = tuple(methods)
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
