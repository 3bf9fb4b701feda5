"""Domains: simulators and their option definitions. Reached by name.

Every option of every domain is also a registered Gymnasium env,
``retread/<Domain>PickPlace-<Option>-v0``; registering costs nothing, the
domain (and for kinova3, MuJoCo) is imported only when an env is made.
"""

from __future__ import annotations

import importlib
from functools import lru_cache

import gymnasium as gym

from retread.domains.base import Domain
from retread.errors import choose

# Imported lazily: the robosuite domain pulls in MuJoCo, which predict-only never needs.
_DOMAINS = {
    "kinematic": "retread.domains.kinematic:KinematicDomain",
    "kinova3": "retread.domains.kinova3:Kinova3Domain",
}
_GYM_PREFIX = {"kinematic": "KinematicPickPlace", "kinova3": "Kinova3PickPlace"}
PICK_PLACE_OPTIONS = ("reach", "grasp", "lift", "carry", "place")


@lru_cache(maxsize=None)
def get_domain(name: str) -> Domain:
    module, cls = _DOMAINS[choose("domain", name, _DOMAINS)].split(":")
    return getattr(importlib.import_module(module), cls)()


def domain_names() -> tuple[str, ...]:
    return tuple(_DOMAINS)


def env_id(domain: str, option: str) -> str:
    return f"retread/{_GYM_PREFIX[domain]}-{option.capitalize()}-v0"


def make_option_env(domain: str, option: str, **kwargs):
    """Gymnasium entry point: the option's env, started from its own origin stager."""
    return get_domain(domain).make_env(option, **kwargs)


for _domain in _DOMAINS:
    for _option in PICK_PLACE_OPTIONS:
        if env_id(_domain, _option) not in gym.registry:
            gym.register(env_id(_domain, _option), entry_point=make_option_env, kwargs={"domain": _domain, "option": _option})
