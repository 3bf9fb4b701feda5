"""retread: reuse trained robot skills in sequences they were never trained for.

Plan a task into options, predict whether each adjacent pair composes, repair what does not, execute::

    import retread

    prediction = retread.predict("pick_place", "kinematic")           # from the zoo's sets, nothing simulated
    report = retread.plan_and_execute("pick_place", "kinematic", episodes=20, workers=2)
    print(report.success)                                               # measured, with a 95 % interval

    reach = retread.load_option("kinova3", "reach")                   # hash-checked, no simulator
    env = reach.make_env()                                              # now MuJoCo is loaded

Importing the package registers one Gymnasium id per option of every domain, ``retread/<Domain>-<Option>-v0``
(``gym.make("retread/Kinova3PickPlace-Reach-v0")``), and nothing heavier: the planner, the oracle, torch and
MuJoCo load when first used.

Extension points: :func:`register_domain`, :func:`register_option` (an option's symbolic model, for the
planner), :func:`register_task` (a :class:`TaskSpec`) and :func:`register_adapter`. What a program registers is
also registered in the worker processes of ``plan_and_execute(..., workers=N)`` and ``evaluate`` (local backend),
wherever the registration call is, inside ``if __name__ == "__main__":`` too; what it registers must be defined
at the top level of a module, as everything a spawn worker receives must be. (A script that starts workers keeps
its work under that guard, as every spawn program does: each worker imports the script.)
See ``examples/custom_task.py`` (a new task) and ``tests/toy_domain.py`` (a new domain).
"""

from __future__ import annotations

import importlib

from retread.domains import env_id, register_domain
from retread.domains.base import Domain

__version__ = "0.1.0"

# name -> the module that defines it, imported on first use (the planner, the oracle and torch are not cheap)
_LAZY = {
    "predict": "retread.planning.predict",
    "plan_and_execute": "retread.experiments.run",
    "evaluate": "retread.experiments.evaluation.protocol",
    "load_option": "retread.adaptation.library",
    "register_option": "retread.planning.htn",
    "register_task": "retread.planning.htn",
    "OptionSchema": "retread.planning.htn",
    "TaskSpec": "retread.planning.htn",
    "register_adapter": "retread.adaptation.adapters",
    "Adapter": "retread.adaptation.adapters",
}

__all__ = ["__version__", "Domain", "env_id", "register_domain", *_LAZY]


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'retread' has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value  # the next access is a plain lookup
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
