"""One error type for bad user input, carrying the fix in its message.

The CLI turns a :class:`RetreadError` into exit code 2 and a single line.
"""

from __future__ import annotations

import difflib
from typing import Iterable


class RetreadError(Exception):
    """Bad input or a missing/corrupt artifact; the message names the fix."""


class RunInUseError(RetreadError):
    """Another process is training in the same run directory (a queue runner skips it and moves on)."""


def did_you_mean(kind: str, name: str, choices: Iterable[str]) -> RetreadError:
    choices = sorted(choices)
    close = difflib.get_close_matches(name, choices, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return RetreadError(f"unknown {kind} {name!r}{hint} (choose from: {', '.join(choices)})")


def choose(kind: str, name: str, choices: Iterable[str]) -> str:
    """Return ``name`` if it is one of ``choices``, else raise a did-you-mean error."""
    choices = list(choices)
    if name not in choices:
        raise did_you_mean(kind, name, choices)
    return name
