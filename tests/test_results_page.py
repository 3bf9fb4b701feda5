"""docs/results.md and the README's headline are what the committed artifacts give (scripts/results_page.py), and the
committed predictions are what the oracle predicts now: a published number cannot drift from its source."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PREDICTIONS = sorted((ROOT / "docs" / "figures").glob("predict-*.json"))
README_MAX_LINES = 150


def test_results_page_and_readme_headline_are_what_the_artifacts_give():
    out = subprocess.run([sys.executable, "scripts/results_page.py", "--check"], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr


def test_readme_is_a_short_users_document():
    assert len((ROOT / "README.md").read_text().splitlines()) <= README_MAX_LINES


def rounded(value):
    """Floats to 9 significant digits, everywhere in a JSON value: what differs beyond them is not a new prediction."""
    if isinstance(value, float):
        return float(f"{value:.9g}")
    if isinstance(value, dict):
        return {k: rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [rounded(v) for v in value]
    return value


@pytest.mark.parametrize("path", PREDICTIONS, ids=[p.stem for p in PREDICTIONS])
def test_committed_predictions_are_what_the_oracle_predicts_now(path):
    from retread.planning.predict import predict

    committed = json.loads(path.read_text())
    now = json.loads(json.dumps(predict(committed["task"], committed["domain"]).to_dict()))
    assert rounded(now) == rounded(committed), (
        f"{path.name} is stale: `retread predict {committed['task']} --domain {committed['domain']} --json > "
        f"docs/figures/{path.name}`, then `python scripts/results_page.py`")
