"""Resume is exact: a run stopped (or killed) at any point and resumed ends with the weights, learning curve,
origin set and replay buffer of the run that never stopped; a checkpoint is one unit, checked on load (issue 20)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from retread.domains import get_domain
from retread.domains.training import option_job
from retread.errors import RetreadError
from retread.skills import io
from retread.skills.samples import SampleSet
from retread.skills.training import read_checkpoint, train
from tiny import tiny_config

DOMAIN = get_domain("kinematic")
JOB = option_job(DOMAIN, "lift")
TESTS = Path(__file__).resolve().parent


def config(steps: int):
    cfg = tiny_config(DOMAIN, "lift", total_steps=steps, seed=3)
    cfg.success_threshold = 2.0  # never converges: every run uses its whole budget
    cfg.checkpoint_every = 100
    return cfg


def quiet(_):
    pass


def outcome(run: Path) -> dict:
    """What a run ends with: its weights (and optimiser state), curve, origin set and replay buffer."""
    from stable_baselines3 import SAC

    model = SAC.load(run / "checkpoint" / "model.zip", device="cpu")
    model.load_replay_buffer(run / "checkpoint" / "replay.pkl")
    buffer = model.replay_buffer
    return {
        "params": {k: v.numpy().copy() for k, v in model.policy.state_dict().items()},
        "updates": model._n_updates,
        "curve": json.loads((run / "checkpoint" / "state.json").read_text())["curve"],
        "origin": SampleSet.load(run / "origin.npz").features,
        "buffer": (buffer.pos, buffer.observations[: buffer.pos].copy(), buffer.actions[: buffer.pos].copy()),
    }


def assert_same(a: dict, b: dict) -> None:
    assert a["params"].keys() == b["params"].keys()
    for name in a["params"]:
        assert np.array_equal(a["params"][name], b["params"][name]), name
    assert a["updates"] == b["updates"] and a["curve"] == b["curve"]
    assert np.array_equal(a["origin"], b["origin"])
    assert a["buffer"][0] == b["buffer"][0]
    assert np.array_equal(a["buffer"][1], b["buffer"][1]) and np.array_equal(a["buffer"][2], b["buffer"][2])


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    run = tmp_path_factory.mktemp("straight") / "run"
    train(JOB, config(500), run, progress=False, log=quiet)
    return outcome(run)


def test_a_split_run_matches_the_straight_run(straight, tmp_path):
    """The issue's 250 + 250-step resume of lift, which lost the episode in progress."""
    run = tmp_path / "run"
    train(JOB, config(250), run, progress=False, log=quiet)
    with np.load(run / "checkpoint" / "episode.npz") as tape:
        assert len(tape["actions0"]) > 0  # stopped mid-episode
    train(JOB, config(500), run, resume=True, progress=False, log=quiet)
    assert_same(outcome(run), straight)


KILLED = """
import sys
sys.path.insert(0, {tests!r})
from test_resume import JOB, config, quiet
from retread.skills.training import train
train(JOB, config(500), {run!r}, progress=False, log=quiet)
"""


def test_kill_9_mid_run_then_resume_matches_the_straight_run(straight, tmp_path):
    run = tmp_path / "run"
    child = subprocess.Popen([sys.executable, "-c", KILLED.format(tests=str(TESTS), run=str(run))])
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and child.poll() is None:
            try:
                if json.loads((run / "checkpoint" / "state.json").read_text())["steps"] >= 200:
                    break
            except (OSError, ValueError, KeyError):  # none yet, or caught mid-swap
                pass
            time.sleep(0.01)
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
    assert child.returncode == -signal.SIGKILL, "the run finished before it was killed"
    assert not (run / "report.json").exists()
    resumed_from = read_checkpoint(run / "checkpoint")["steps"]
    assert 200 <= resumed_from < 500
    train(JOB, config(500), run, resume=True, progress=False, log=quiet)
    assert_same(outcome(run), straight)


@pytest.fixture
def checkpointed(tmp_path):
    run = tmp_path / "run"
    train(JOB, config(250), run, progress=False, log=quiet)
    return run


def test_a_part_that_does_not_match_the_manifest_is_refused(checkpointed):
    with open(checkpointed / "checkpoint" / "model.zip", "ab") as f:
        f.write(b"half of another save")
    written = (checkpointed / "config.yml").read_bytes()
    with pytest.raises(RetreadError, match=r"model.zip does not match its SHA-256 .* delete .* or restore it"):
        train(JOB, config(500), checkpointed, resume=True, progress=False, log=quiet)
    assert (checkpointed / "config.yml").read_bytes() == written  # a refused resume rewrites nothing


def test_a_refused_budget_leaves_the_run_as_it_was(checkpointed):
    """The issue's `adapt --budget 1e23` rewrote a committed run's config.yml before anything was checked."""
    before = {p: p.read_bytes() for p in checkpointed.rglob("*") if p.is_file()}
    with pytest.raises(RetreadError, match="--steps above 250"):
        train(JOB, config(250), checkpointed, resume=True, progress=False, log=quiet)
    assert {p: p.read_bytes() for p in checkpointed.rglob("*") if p.is_file()} == before


def test_parts_of_two_saves_are_refused(checkpointed):
    state = json.loads((checkpointed / "checkpoint" / "state.json").read_text())
    manifest = json.loads((checkpointed / "checkpoint" / "manifest.json").read_text())
    manifest["files"].pop("state.json")  # a checkpoint written before the manifest named the state
    (checkpointed / "checkpoint" / "manifest.json").write_text(json.dumps({**manifest, "steps": state["steps"] - 100}))
    with pytest.raises(RetreadError, match="mixes two saves"):
        train(JOB, config(500), checkpointed, resume=True, progress=False, log=quiet)


def test_a_checkpoint_from_before_exact_resume_still_loads(checkpointed):
    """Committed checkpoints (runs/) have no episode tape, replay buffer, cached Gaussian or action-space state."""
    folder = checkpointed / "checkpoint"
    for name in ("episode.npz", "replay.pkl"):
        (folder / name).unlink()
    state = json.loads((folder / "state.json").read_text())
    for key in ("numpy_gauss", "action_space"):
        del state["rng"][key]
    (folder / "state.json").write_text(json.dumps(state))
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["files"] = {name: manifest["files"][name] for name in ("model.zip", "origin.npz")}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    logged = []
    result = train(JOB, config(500), checkpointed, resume=True, progress=False, log=logged.append)
    assert result.steps == 500
    assert any("empty replay buffer" in line for line in logged)
    assert any("episodes in progress start over" in line for line in logged)


def test_committed_checkpoints_are_whole():
    """Every checkpoint shipped under runs/ passes the load-time check (read only)."""
    for folder in sorted((TESTS.parent / "runs").glob("*/*/checkpoint")):
        if (folder.parent / ".lock").exists() and _locked(folder.parent / ".lock"):
            continue  # a run training right now rewrites its checkpoint
        read_checkpoint(folder)


def _locked(lock: Path) -> bool:
    import fcntl

    with open(lock) as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(handle, fcntl.LOCK_UN)
    return False


# --- the swap itself ---------------------------------------------------------------


def _folder(path: Path, text: str) -> None:
    with io.atomic_dir(path) as staging:
        (staging / "a").write_text(text)
        (staging / "b").write_text(text)


def test_a_crash_while_staging_leaves_the_old_folder(tmp_path):
    _folder(tmp_path / "checkpoint", "old")
    with pytest.raises(KeyboardInterrupt):
        with io.atomic_dir(tmp_path / "checkpoint") as staging:
            (staging / "a").write_text("new")
            raise KeyboardInterrupt
    assert {p.name: p.read_text() for p in (tmp_path / "checkpoint").iterdir()} == {"a": "old", "b": "old"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint"]


def test_a_crash_between_the_two_renames_is_undone(tmp_path, monkeypatch):
    _folder(tmp_path / "checkpoint", "old")
    real, calls = os.replace, []

    def dies_on_the_second(src, dst):
        calls.append(src)
        if len(calls) == 2:
            raise SystemExit("killed")
        real(src, dst)

    monkeypatch.setattr(io.os, "replace", dies_on_the_second)
    with pytest.raises(SystemExit):
        _folder(tmp_path / "checkpoint", "new")
    monkeypatch.setattr(io.os, "replace", real)
    assert not (tmp_path / "checkpoint").exists()  # what the crash left: the old folder set aside
    io.recover_dir(tmp_path / "checkpoint")
    assert {p.name: p.read_text() for p in (tmp_path / "checkpoint").iterdir()} == {"a": "old", "b": "old"}
    _folder(tmp_path / "checkpoint", "new")
    assert {p.name: p.read_text() for p in (tmp_path / "checkpoint").iterdir()} == {"a": "new", "b": "new"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint"]
