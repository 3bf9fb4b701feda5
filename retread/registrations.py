"""The registrations a program made (domains, option models, tasks, adapters), so that its worker processes make them too.

A spawn worker is a fresh interpreter: importing retread registers the built-in domains, tasks and adapters, but
not what the user's program registered (a script's ``if __name__ == "__main__":`` block does not run there).
Each public ``register_*`` function records its call with :func:`remember`; the process pool
(:mod:`retread.experiments.pool`) hands every worker the :func:`snapshot` and the worker :func:`replay`\\ s it before
its first task. Registering a name again replaces it, so replaying what a worker already has changes nothing.

What is registered travels to the workers by pickle: define the domain's class, the HTN methods and the adapter's
class at the top level of a module (the script itself is fine, a notebook cell or a lambda is not).
"""

from __future__ import annotations

import pickle
from typing import Any, Callable

from retread.errors import RetreadError

# (register function, positional arguments, keyword arguments)
Registration = tuple[Callable[..., None], tuple[Any, ...], dict[str, Any]]

_MADE: list[Registration] = []


def remember(register: Callable[..., None], *args: Any, **kwargs: Any) -> None:
    """Record one call of a public ``register_*`` function; that function calls this once it has registered."""
    _MADE.append((register, args, kwargs))


def snapshot() -> tuple[Registration, ...]:
    """Every registration this process made, in order, each checked to pickle (a worker needs all of them)."""
    for register, args, kwargs in _MADE:
        try:
            pickle.dumps((register, args, kwargs))
        except (pickle.PicklingError, AttributeError, TypeError) as exc:
            raise RetreadError(
                f"{register.__name__}({', '.join(map(repr, args))}) cannot be sent to worker processes ({exc}); "
                "define what it registers at the top level of a module, or run with workers=1"
            ) from None
    return tuple(_MADE)


def replay(registrations: tuple[Registration, ...]) -> None:
    """Make the registrations of :func:`snapshot` in this process."""
    for register, args, kwargs in registrations:
        register(*args, **kwargs)
