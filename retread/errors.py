"""One error type for bad user input, carrying the fix in its message, and the checks that raise it.

The CLI turns a :class:`RetreadError` into exit code 2 and a single line.
:func:`validated` checks the arguments of the public entry points and of every
CLI command by name, with the rules in :data:`ARGUMENTS`, so a bad number reads
the same from the shell and from Python.
"""

from __future__ import annotations

import difflib
import functools
import inspect
import math
import numbers
import os
from typing import Callable, Iterable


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
    if not isinstance(name, str):
        raise RetreadError(f"{kind} must be a name, one of {', '.join(map(str, choices))}; got {name!r}")
    if name not in choices:
        raise did_you_mean(kind, name, choices)
    return name


# --- argument checks ------------------------------------------------------------

MAX_SEED = 2**32 - 1  # NumPy's global seeding (SB3, training) takes unsigned 32-bit seeds
MAX_STEPS = 10**9  # env steps: weeks of even the kinematic domain, so anything larger is a typo
MAX_EPISODES = 10**7
MAX_WORKERS = 4096


def whole(label: str, value, low: int, high: int) -> int:
    """``value`` if it is an integer (not a bool) in [low, high], else an error naming ``label`` and the range."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not low <= value <= high:
        raise RetreadError(f"{label} must be a whole number from {low} to {high}, got {value!r}")
    return int(value)


def finite(label: str, value, low: float, high: float) -> float:
    """``value`` if it is a finite real number in [low, high] (nan and inf are refused), else an error."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or not low <= value <= high:
        raise RetreadError(f"{label} must be a finite number from {low:g} to {high:g}, got {value!r}")
    return float(value)


def _of_type(kinds: tuple[type, ...], what: str) -> Callable[[str, object], None]:
    def check(label: str, value) -> None:
        if not isinstance(value, kinds):
            raise RetreadError(f"{label} must be {what}, got {value!r}")
    return check


def _ranged(check, *bounds) -> Callable[[str, object], None]:
    return lambda label, value: check(label, value, *bounds)


_name = _of_type((str,), "a name")
_path = _of_type((str, os.PathLike), "a file path")
_flag = _of_type((bool,), "True or False")
_count = _ranged(whole, 1, MAX_EPISODES)
_steps = _ranged(whole, 1, MAX_STEPS)

#: Every argument of a public entry point that is checked, by parameter name, with its rule.
ARGUMENTS: dict[str, Callable[[str, object], object]] = {
    **dict.fromkeys(("task", "domain", "method", "estimator", "backend", "address", "option", "variant",
                     "upstream", "downstream", "upstream_variant"), _name),
    **dict.fromkeys(("ledger", "run_dir", "zoo"), _path),
    **dict.fromkeys(("resume", "publish_to_zoo", "force", "train_missing"), _flag),
    **dict.fromkeys(("episodes", "sets", "episodes_per_set"), _count),
    "measure_episodes": _ranged(whole, 0, MAX_EPISODES),  # 0: adapt without measuring the pair
    "steps": _steps,
    "budget": _ranged(whole, 0, MAX_STEPS),  # 0: repair only from the zoo, train nothing
    "target": _ranged(finite, 0.01, 1.0),
    "seed": _ranged(whole, 0, MAX_SEED),
    "workers": _ranged(whole, 1, MAX_WORKERS),
    "max_replans": _ranged(whole, 0, 100),
    "threshold": _ranged(finite, 0.0, 1.0),
}


def flag_label(name: str) -> str:
    """How a parameter is spelt on the command line, which is how errors name it."""
    return "--" + name.replace("_", "-")


def check_arguments(**named) -> None:
    """Check each named argument against its rule in :data:`ARGUMENTS` (names without one are not checked)."""
    for name, value in named.items():
        if name in ARGUMENTS:
            ARGUMENTS[name](flag_label(name), value)


def validated(function=None, *, unchecked: tuple[str, ...] = ()):
    """Check the arguments a call passes to ``function`` before it runs; None passes where it is the default.

    ``unchecked`` names parameters whose rule does not apply (the training functions take a Domain, not its name).
    """
    if function is None:
        return functools.partial(validated, unchecked=unchecked)
    signature = inspect.signature(function)
    # a CLI command's default is typer's Option(...) object: what counts is the default inside it
    optional = {name for name, p in signature.parameters.items() if getattr(p.default, "default", p.default) is None}

    @functools.wraps(function)
    def checked(*args, **kwargs):
        try:
            given = signature.bind(*args, **kwargs).arguments
        except TypeError as exc:  # a misspelt keyword or a missing argument: still one line
            raise RetreadError(f"{function.__name__}(): {exc}") from None
        check_arguments(**{name: value for name, value in given.items()
                           if name not in unchecked and not (value is None and name in optional)})
        return function(*args, **kwargs)

    return checked
