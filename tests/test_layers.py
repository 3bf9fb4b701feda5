"""Imports flow one way through the layers of the design; a lower layer never imports a higher one.

Every import in ``retread/`` counts, the ones inside functions too: a lazy import is still a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "retread"

# rank of each part of the package: a module may import its own part and any of lower rank. Parts of the same
# rank are siblings and do not import each other (domains and composability both build on skills only), except
# the shared modules of rank 0, which every layer uses.
LAYERS = {
    "retread.errors": 0, "retread.stats": 0, "retread.defaults": 0, "retread.registrations": 0,
    "retread.skills": 1,
    "retread.domains": 2, "retread.composability": 2,
    "retread.adaptation": 3,
    "retread.planning": 4,
    "retread.experiments": 5,
    "retread.cli": 6, "retread": 6,  # the command line and the front door (retread/__init__.py)
}


def part(module: str) -> str:
    """The part of the package ``module`` belongs to: its longest prefix in LAYERS."""
    names = module.split(".")
    for n in range(len(names), 0, -1):
        if ".".join(names[:n]) in LAYERS:
            return ".".join(names[:n])
    raise KeyError(module)


def module_name(path: Path) -> str:
    relative = path.relative_to(PACKAGE.parent).with_suffix("")
    names = relative.parts[:-1] if relative.name == "__init__" else relative.parts
    return ".".join(names)


def imported(path: Path) -> set[str]:
    """Every retread module ``path`` imports, at the top or inside a function."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return {name for name in names if name == "retread" or name.startswith("retread.")}


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_every_module_has_a_rank():
    """A new top-level module or subpackage gets its rank in LAYERS (it would otherwise pass as the front door)."""
    assert [module_name(p) for p in MODULES if part(module_name(p)) == "retread"] == ["retread"]


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_flow_down_the_layers(path):
    here = part(module_name(path))
    wrong = []
    for name in sorted(imported(path)):
        there = part(name)
        if there == here:
            continue
        if LAYERS[there] > LAYERS[here] or (LAYERS[there] == LAYERS[here] and LAYERS[here] > 0):
            wrong.append(f"{name} ({there}, rank {LAYERS[there]})")
    assert not wrong, f"{module_name(path)} ({here}, rank {LAYERS[here]}) imports a layer above or beside it: {wrong}"
