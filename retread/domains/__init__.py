"""Domains: simulators and their option definitions. Reached by name."""

from __future__ import annotations

import importlib
from functools import lru_cache

from retread.domains.base import Domain
from retread.errors import choose

# Imported lazily: the robosuite domain pulls in MuJoCo, which predict-only never needs.
_DOMAINS = {
    "kinematic": "retread.domains.kinematic:KinematicDomain",
    "kinova3": "retread.domains.kinova3:Kinova3Domain",
}


@lru_cache(maxsize=None)
def get_domain(name: str) -> Domain:
    module, cls = _DOMAINS[choose("domain", name, _DOMAINS)].split(":")
    return getattr(importlib.import_module(module), cls)()


def domain_names() -> tuple[str, ...]:
    return tuple(_DOMAINS)
