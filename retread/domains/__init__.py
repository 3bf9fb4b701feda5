"""Domains: simulators and their option definitions. Reached by name.

Every option of every registered domain is also a Gymnasium env, ``retread/<prefix>-<Option>-v0``
(``retread/Kinova3PickPlace-Reach-v0``), registered from the domain's own ``option_names``. Registering costs
nothing: a domain module must import cheaply (pure numpy predicates), and the simulator (for kinova3, MuJoCo) is
built only when an env is made.
"""

from __future__ import annotations

import gymnasium as gym

from retread.domains.base import Domain
from retread.errors import RetreadError, choose
from retread.registrations import remember

_DOMAINS: dict[str, Domain] = {}
_ENV_PREFIX: dict[str, str] = {}


def register_domain(domain: Domain, *, env_prefix: str | None = None) -> None:
    """Make ``domain`` reachable by its ``name``, everywhere a domain is named, and give each of its options a
    Gymnasium id.

    After ``register_domain(MyDomain())``, ``"mydomain"`` works as the ``domain`` of :func:`retread.predict`,
    :func:`retread.plan_and_execute`, :func:`retread.evaluate`, :func:`retread.load_option` and the CLI's
    ``--domain``, also in their worker processes, and ``gym.make("retread/<env_prefix>-<Option>-v0")`` makes
    the env of each option in ``domain.option_names`` (``env_prefix`` defaults to the name, capitalised).

    ``domain`` is an instance of a :class:`~retread.domains.base.Domain` subclass defined at the top level of a
    module, cheap to make and to pickle: the simulator is built by its ``make_simulator``. Its trained options
    live in ``domain.zoo_dir`` and its hyperparameters in ``domain.config_path`` (override both for a domain
    outside the package). Registering a name again replaces the domain.
    """
    _add_domain(domain, env_prefix)
    remember(register_domain, domain, env_prefix=env_prefix)


def _add_domain(domain: Domain, env_prefix: str | None) -> None:
    if not isinstance(domain, Domain):
        raise RetreadError(f"register_domain takes a Domain instance, got {domain!r}")
    _DOMAINS[domain.name] = domain
    _ENV_PREFIX[domain.name] = env_prefix or domain.name.capitalize()
    for option in domain.option_names:
        if env_id(domain.name, option) not in gym.registry:  # a worker replaying what it already has
            gym.register(env_id(domain.name, option), entry_point="retread.domains:make_option_env",
                         kwargs={"domain": domain.name, "option": option})


def get_domain(name: str) -> Domain:
    return _DOMAINS[choose("domain", name, _DOMAINS)]


def domain_names() -> tuple[str, ...]:
    return tuple(_DOMAINS)


def env_id(domain: str, option: str) -> str:
    """The Gymnasium id of ``option`` of ``domain``: ``retread/Kinova3PickPlace-Reach-v0``."""
    return f"retread/{_ENV_PREFIX[choose('domain', domain, _ENV_PREFIX)]}-{option.title().replace('_', '')}-v0"


def make_option_env(domain: str, option: str, **kwargs):
    """Gymnasium entry point: the option's env, started from its own origin stager."""
    return get_domain(domain).make_env(option, **kwargs)


def _register_builtin() -> None:
    from retread.domains.kinematic import KinematicDomain
    from retread.domains.kinova3 import Kinova3Domain, Kinova3DoorDomain

    _add_domain(KinematicDomain(), "KinematicPickPlace")
    _add_domain(Kinova3Domain(), "Kinova3PickPlace")
    _add_domain(Kinova3DoorDomain(), "Kinova3Door")


_register_builtin()
