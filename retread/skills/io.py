"""Atomic writes and content hashes: a crash mid-save never leaves a broken artifact."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

import numpy as np

from retread.errors import RetreadError, RunInUseError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temp path next to ``path``; on success it replaces ``path`` in one rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _beside(path: Path, role: str) -> Path:
    return path.with_name(f".{path.name}.{role}")


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Yield an empty staging folder beside ``path``; on success it replaces ``path`` whole.

    Readers find the old folder or the new one, never a mix of the two. The swap is two renames
    (``path`` aside, the staging folder in); a crash between them leaves the old folder aside, whole,
    and :func:`recover_dir` puts it back. The caller holds the folder's parent exclusively.
    """
    path = Path(path)
    staging, old = _beside(path, "new"), _beside(path, "old")
    recover_dir(path)
    staging.mkdir(parents=True)
    try:
        yield staging
        for file in staging.rglob("*"):
            if file.is_file():
                _fsync(file)
        _fsync(staging)
        if path.exists():
            os.replace(path, old)
        os.replace(staging, path)
        _fsync(path.parent)
        shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def recover_dir(path: str | os.PathLike) -> None:
    """Undo what a crash left of an :func:`atomic_dir` swap: the old folder comes back if nothing replaced it."""
    path = Path(path)
    old = _beside(path, "old")
    if old.exists():
        if path.exists():  # the crash came after the swap, before the clean-up
            shutil.rmtree(old)
        else:
            os.replace(old, path)
    shutil.rmtree(_beside(path, "new"), ignore_errors=True)  # a crash before the swap: half written


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_json_atomic(path: str | os.PathLike, obj) -> None:
    write_bytes_atomic(path, (json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n").encode())


def write_npz_atomic(path: str | os.PathLike, **arrays) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)


def _jsonable(value):
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def sha256_file(path: str | os.PathLike) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


_HELD: set[Path] = set()


@contextlib.contextmanager
def exclusive_dir(folder: str | os.PathLike, what: str = "trained") -> Iterator[None]:
    """Hold ``folder/.lock`` while working in it, so a second process cannot write the same run.

    The lock is an ``flock``: the kernel drops it when the holder dies, so a killed run never
    leaves a stale lock behind. Re-entering it in the holding process is a no-op (an adapter
    holds its run directory around the training run inside it).
    """
    folder = Path(folder).resolve()
    if folder in _HELD:
        yield
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a --run-dir naming a file, or a place that cannot be written
        raise RetreadError(f"cannot work in {folder} ({exc.strerror}); choose a folder that can be created there") from None
    with open(folder / ".lock", "a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            raise RunInUseError(
                f"{folder} is being {what} by pid {holder}; wait for it to finish or stop it (nothing was changed)"
            ) from None
        handle.seek(0)
        handle.truncate()
        handle.write(str(os.getpid()))
        handle.flush()
        _HELD.add(folder)
        try:
            yield
        finally:
            _HELD.discard(folder)
