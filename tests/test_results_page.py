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


PREDICTION_TOLERANCE = 2.5e-3  # a quarter of a point, far below any interval the page prints


def differences(now, committed, where=""):
    """Where two JSON values differ, floats beyond PREDICTION_TOLERANCE: another CPU's float rounding can swap a
    tied nearest neighbour and flip one pushed sample of 3 000 (0.03 points, 0.1 after a product), which is not a
    new prediction."""
    if isinstance(now, float) and isinstance(committed, (int, float)):
        return [] if abs(now - committed) <= PREDICTION_TOLERANCE else [f"{where}: {committed} -> {now}"]
    if isinstance(now, dict) and isinstance(committed, dict):
        if now.keys() != committed.keys():
            return [f"{where}: keys {sorted(committed)} -> {sorted(now)}"]
        return [d for k in now for d in differences(now[k], committed[k], f"{where}.{k}")]
    if isinstance(now, list) and isinstance(committed, list):
        if len(now) != len(committed):
            return [f"{where}: {len(committed)} items -> {len(now)}"]
        return [d for i, (a, b) in enumerate(zip(now, committed)) for d in differences(a, b, f"{where}[{i}]")]
    return [] if now == committed else [f"{where}: {committed} -> {now}"]


@pytest.mark.parametrize("path", PREDICTIONS, ids=[p.stem for p in PREDICTIONS])
def test_committed_predictions_are_what_the_oracle_predicts_now(path):
    from retread.planning.predict import predict

    committed = json.loads(path.read_text())
    now = json.loads(json.dumps(predict(committed["task"], committed["domain"]).to_dict()))
    changed = differences(now, committed)
    assert not changed, (
        f"{path.name} is stale ({'; '.join(changed[:3])}): `retread predict {committed['task']} "
        f"--domain {committed['domain']} --json > docs/figures/{path.name}`, then `python scripts/results_page.py`")
