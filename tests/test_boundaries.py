"""Nothing a user types corrupts the zoo or prints a traceback (issue 20).

Every case runs the CLI (or the public API) in a sandbox: the current directory is a temporary folder holding a
copy of ``runs/kinematic`` and the domains' zoo folders point at temporary copies, so nothing here can write the
real zoo or runs. Each case must exit non-zero (2 for usage) with one line naming the fix, and leave every file
of the sandbox byte-identical.
"""

from __future__ import annotations

import hashlib
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

import retread.experiments.evaluation.ledger as ledger_module
from retread.cli import main
from retread.domains import get_domain
from retread.domains.base import Domain
from retread.errors import RetreadError
from retread.experiments.evaluation.ledger import Ledger
from retread.experiments.evaluation.protocol import evaluate, load_report
from retread.experiments.run import plan_and_execute
from retread.planning.predict import predict
from retread.skills.samples import SampleSet
from retread.skills.zoo import read_entry

REPO = Path(__file__).resolve().parents[1]
KINEMATIC = get_domain("kinematic")
SHIPPED = KINEMATIC.zoo_dir
needs_zoo = pytest.mark.skipif(not all((SHIPPED / o / "manifest.json").exists() for o in KINEMATIC.option_names),
                               reason="kinematic zoo not trained")
# the shipped kinematic hyperparameters, made tiny: a training run takes seconds
TINY = {"eval_every": 200, "eval_episodes": 2, "confirm_episodes": 2, "checkpoint_every": 200, "result_episodes": 10,
        "probe_episodes": 10, "algo_kwargs": {"learning_starts": 100, "buffer_size": 2000, "batch_size": 32},
        "policy_kwargs": {"net_arch": [16, 16]}}


def snapshot(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def sandbox(tmp_path, monkeypatch):
    """cwd = a folder with a copy of runs/kinematic; every domain's zoo = a copy (kinematic) or an empty folder."""
    shutil.copytree(SHIPPED, tmp_path / "zoo" / "kinematic")
    (tmp_path / "zoo" / "kinova3").mkdir()
    if (REPO / "runs" / "kinematic").exists():
        shutil.copytree(REPO / "runs" / "kinematic", tmp_path / "runs" / "kinematic")
    monkeypatch.setattr(Domain, "zoo_dir", property(lambda self: tmp_path / "zoo" / self.name))
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.fixture
def tiny_yaml(sandbox, monkeypatch):
    """The kinematic domain reads its hyperparameters from a tiny copy of its YAML."""
    data = yaml.safe_load(KINEMATIC.config_path.read_text())
    data["default"] = {**data["default"], **TINY, "algo_kwargs": {**data["default"]["algo_kwargs"], **TINY["algo_kwargs"]}}
    path = sandbox / "kinematic.yml"
    path.write_text(yaml.safe_dump(data))
    original = Domain.config_path
    monkeypatch.setattr(Domain, "config_path", property(lambda self: path if self.name == "kinematic" else original.fget(self)))
    return path


def refused(argv, capsys, fragment: str, code: int = 2, quiet: bool = True) -> str:
    """Run the CLI: it exits ``code`` with one line on stderr holding ``fragment`` (and, ``quiet``, prints nothing else)."""
    assert main(argv) == code
    out, err = capsys.readouterr()
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: "), err
    assert fragment in err, err
    assert out == "" or not quiet, out
    return err


USAGE = [
    # the cases
    (["train", "lift", "--domain", "kinematic", "--steps", "-5"], "--steps must be a whole number from 1"),
    (["run", "pick_place", "--domain", "kinematic", "--episodes", "-3"], "--episodes must be a whole number from 1"),
    (["run", "pick_place", "--domain", "kinematic", "--episodes", "abc"], "Invalid value for '--episodes'"),
    (["run", "pick_place", "--domain", "kinematic", "--episodes", "0"], "--episodes must be a whole number from 1"),
    (["evaluate", "pick_place", "--domain", "kinematic", "--sets", "0"], "--sets must be a whole number from 1"),
    (["predict", "pick_place", "--domain", "kinematic", "--seed", "-1"], "--seed must be a whole number from 0"),
    (["predict", "pick_place", "--domain", "kinematic", "--threshold", "nan"], "--threshold must be a finite number from 0 to 1"),
    (["predict", "pick_place", "--domain", "kinematic", "--threshold", "5"], "--threshold must be a finite number from 0 to 1"),
    (["adapt", "carry", "place", "--method", "rm-support-finetune", "--after", "reach,grasp,lift", "--budget",
      "100000000000000000000000"], "to 1000000000, got 100000000000000000000000"),
    (["adapt", "carry", "place", "--method", "origin", "--budget", "1e23"], "Invalid value for '--budget'"),
    # and every other number a command takes
    (["train", "lift", "--domain", "kinematic", "--seed", "-1"], "--seed must be"),
    (["run", "pick_place", "--domain", "kinematic", "--workers", "0"], "--workers must be"),
    (["run", "pick_place", "--domain", "kinematic", "--budget", "-1"], "--budget must be"),
    (["run", "pick_place", "--domain", "kinematic", "--seed", "4294967296"], "--seed must be"),
    (["evaluate", "pick_place", "--domain", "kinematic", "--episodes-per-set", "0"], "--episodes-per-set must be"),
    (["evaluate", "pick_place", "--domain", "kinematic", "--workers", "0"], "--workers must be"),
    (["evaluate", "pick_place", "--domain", "kinematic", "--seed", "-2"], "--seed must be"),
    (["evaluate-option", "lift", "--domain", "kinematic", "--episodes", "0"], "--episodes must be"),
    (["evaluate-option", "lift", "--domain", "kinematic", "--seed", "-1"], "--seed must be"),
    (["probe", "lift", "--domain", "kinematic", "--episodes", "0"], "--episodes must be"),
    (["probe", "lift", "--domain", "kinematic", "--seed", "-1"], "--seed must be"),
    (["adapt", "carry", "place", "--method", "origin", "--domain", "kinematic", "--measure-episodes", "-1"], "--measure-episodes must be"),
    (["adapt", "carry", "place", "--method", "origin", "--domain", "kinematic", "--seed", "-1"], "--seed must be"),
    (["predict", "pick_place", "--domain", "kinematic", "--threshold", "inf"], "--threshold must be a finite number"),
    (["run", "--bogus"], "No such option: --bogus"),
    # paths that cannot be written
    (["train", "lift", "--domain", "kinematic", "--run-dir", "/proc/retread-run"], "cannot work in /proc/retread-run"),
    (["plot", "samples", "--domain", "kinematic", "--out", "/proc/retread.png"], "cannot write /proc/retread"),
]


@pytest.mark.parametrize("argv, fragment", USAGE, ids=[" ".join(a[:1] + a[-2:]) for a, _ in USAGE])
def test_usage_errors_are_one_line_exit_2_and_change_nothing(argv, fragment, sandbox, capsys):
    before = snapshot(sandbox)
    refused(argv, capsys, fragment)
    assert snapshot(sandbox) == before


def test_the_installed_console_script_prints_typer_usage_errors_as_one_line():
    """The exception path end to end, with whichever click the installed typer parses with."""
    done = subprocess.run([sys.executable, "-m", "retread.cli", "run", "--episodes", "abc"], capture_output=True, text=True)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and done.stderr.startswith("error: Invalid value for '--episodes'"), done.stderr


def test_ctrl_c_exits_130_without_a_traceback(monkeypatch, capsys):
    import retread.planning.predict as predict_module

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(predict_module, "predict", interrupted)
    assert main(["predict", "pick_place", "--domain", "kinematic"]) == 130
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize("call, fragment", [
    (lambda: plan_and_execute("pick_place", "kinematic", episodes="3"), "--episodes must be a whole number"),
    (lambda: plan_and_execute("pick_place", "kinematic", episodes=0), "--episodes must be"),
    (lambda: plan_and_execute("pick_place", "kinematic", threshold=float("nan")), "--threshold must be"),
    (lambda: plan_and_execute("pick_place", 3), "--domain must be a name"),
    (lambda: plan_and_execute("pick_place", "kinematic", episods=3), "unexpected keyword argument 'episods'"),
    (lambda: predict("pick_place", domain=["kinova3"]), "--domain must be a name"),
    (lambda: predict("pick_place", "kinematic", seed=-1), "--seed must be"),
    (lambda: predict("pick_place", "kinematic", variants=["grasp"]), "variants must map option names"),
    (lambda: predict(3, "kinematic"), "--task must be a name"),
    (lambda: evaluate("pick_place", "kinematic", sets=0), "--sets must be"),
    (lambda: evaluate("pick_place", "kinematic", episodes_per_set=2.5), "--episodes-per-set must be"),
    (lambda: evaluate("pick_place", "kinematic", variants="independent"), "variants must be a list of names"),
    (lambda: evaluate("pick_place", "kinematic", ledger=5), "--ledger must be a file path"),
])
def test_the_public_api_checks_what_the_cli_checks(call, fragment, sandbox):
    before = snapshot(sandbox)
    with pytest.raises(RetreadError, match=fragment.replace("(", r"\(")):
        call()
    assert snapshot(sandbox) == before


# --- the zoo is never lowered ------------------------------------------------------


@needs_zoo
def test_an_unconverged_run_is_not_published_over_a_converged_option(tiny_yaml, sandbox, capsys):
    """The issue's `train lift --steps -5`, with a number that is valid but trains nothing useful."""
    before = snapshot(sandbox / "zoo")
    err = refused(["train", "lift", "--domain", "kinematic", "--steps", "300", "--seed", "5"], capsys, "did not converge",
                  quiet=False)
    assert "runs/kinematic/lift-seed5" in err and "--force" in err
    assert snapshot(sandbox / "zoo") == before
    assert (sandbox / "runs" / "kinematic" / "lift-seed5" / "report.json").exists()  # the run is kept
    # predict still works on the untouched entry
    assert main(["predict", "pick_place", "--domain", "kinematic", "--json"]) == 0
    capsys.readouterr()

    # the same command with --force publishes the finished run as it is, without training it again
    assert main(["train", "lift", "--domain", "kinematic", "--steps", "300", "--seed", "5", "--force"]) == 0
    assert "published to" in capsys.readouterr().out
    assert read_entry(sandbox / "zoo" / "kinematic" / "lift").manifest["steps"] == 300


@needs_zoo
def test_publish_refuses_a_lower_measurement_and_force_overrides(tmp_path):
    from retread.domains.training import option_job
    from retread.skills.training import train
    from retread.skills.zoo import check_publishable, publish
    from tiny import tiny_config

    run = tmp_path / "run"
    config = tiny_config(KINEMATIC, "lift", total_steps=300, seed=2)
    config.success_threshold = 2.0
    train(option_job(KINEMATIC, "lift"), config, run, progress=False, log=lambda _: None)
    zoo = tmp_path / "zoo"
    shutil.copytree(SHIPPED / "lift", zoo / "lift")
    before = snapshot(zoo)
    shipped = read_entry(zoo / "lift").manifest
    report = {"converged": True, "steps": 300, "success": {"rate": shipped["success_own_origin"]["rate"] - 0.01}}
    with pytest.raises(RetreadError, match=f"below the entry it would replace .*the run is kept in {run}"):
        check_publishable(run, zoo / "lift", report, "independent", force=False)
    with pytest.raises(RetreadError, match="did not converge"):
        publish(run, zoo / "lift", {"name": "lift", "kind": "independent"})
    with pytest.raises(RetreadError, match="below the entry it would replace"):  # adapted entries: never lowered either
        publish(run, zoo / "lift", {"name": "lift", "kind": "adapted"})
    assert snapshot(zoo) == before
    entry = publish(run, zoo / "lift", {"name": "lift", "kind": "independent"}, force=True)
    assert read_entry(entry.path).manifest["steps"] == 300

    # a run that finished no episode has nothing to publish, whatever --force says
    origin = SampleSet.load(run / "origin.npz")
    origin.subset(origin.features[:, 0] > 1e9).save(run / "origin.npz")
    before = snapshot(zoo)
    with pytest.raises(RetreadError, match="origin.npz holds no episodes"):
        publish(run, zoo / "lift", {"name": "lift", "kind": "independent"}, force=True)
    assert snapshot(zoo) == before


@needs_zoo
def test_a_zoo_entry_with_an_empty_set_is_a_clear_error(sandbox, capsys):
    entry = read_entry(sandbox / "zoo" / "kinematic" / "lift")
    origin = entry.sample_set("origin")
    entry.replace_set("origin", origin.subset(origin.features[:, 0] > 1e9))  # keeps no row
    refused(["predict", "pick_place", "--domain", "kinematic"], capsys, "has an empty origin set")
    refused(["run", "pick_place", "--domain", "kinematic", "--episodes", "1"], capsys, "has an empty origin set")


# --- config errors name the file, the key and the valid names --------------------------


@pytest.mark.parametrize("block, key, fragment", [
    ("algo_kwargs", "learnin_rate", "algo_kwargs: unknown SAC setting 'learnin_rate'; did you mean 'learning_rate'?"),
    ("policy_kwargs", "net_arc", "policy_kwargs: unknown SAC setting 'net_arc'; did you mean 'net_arch'?"),
    ("finetune_kwargs", "learning_rat", "finetune_kwargs: unknown SAC setting 'learning_rat'; did you mean 'learning_rate'?"),
    ("residual_kwargs", "initial_log_st", "residual_kwargs: unknown SAC setting 'initial_log_st'; did you mean 'initial_log_std'?"),
])
def test_a_typo_inside_a_nested_config_key_names_file_key_and_choices(block, key, fragment, tiny_yaml, sandbox, capsys):
    data = yaml.safe_load(tiny_yaml.read_text())
    data["lift"] = {block: {key: 0.001}}
    tiny_yaml.write_text(yaml.safe_dump(data))
    before = snapshot(sandbox)
    err = refused(["train", "lift", "--domain", "kinematic", "--steps", "300"], capsys, fragment)
    assert f"{tiny_yaml} [lift]" in err and "choose from:" in err
    assert snapshot(sandbox) == before


def test_a_bad_scalar_in_the_config_names_file_and_key(tiny_yaml, sandbox, capsys):
    data = yaml.safe_load(tiny_yaml.read_text())
    data["lift"] = {"eval_episodes": 0}
    tiny_yaml.write_text(yaml.safe_dump(data))
    refused(["train", "lift", "--domain", "kinematic"], capsys, f"{tiny_yaml} [lift]: eval_episodes must be a whole number")
    data["lift"] = {"residual_kwargs": {"initial_log_std": 5}}
    tiny_yaml.write_text(yaml.safe_dump(data))
    refused(["train", "lift", "--domain", "kinematic"], capsys, f"{tiny_yaml} [lift]: residual_kwargs: initial_log_std")


# --- ledgers ---------------------------------------------------------------------


def _ledger_case(sandbox, kind: str) -> Path:
    if kind == "garbage":
        (sandbox / "garbage.sqlite").write_bytes(b"this is not sqlite" * 100)
        return sandbox / "garbage.sqlite"
    if kind == "folder":
        (sandbox / "a-folder.sqlite").mkdir()
        return sandbox / "a-folder.sqlite"
    if kind == "other-schema":
        with sqlite3.connect(sandbox / "other.sqlite") as db:
            db.executescript("CREATE TABLE meta (key TEXT, value TEXT); INSERT INTO meta VALUES ('schema_version', '1');"
                             "CREATE TABLE episodes (x INTEGER);")
        return sandbox / "other.sqlite"
    return Path("/proc/retread-ledger.sqlite")  # unwritable, even for root


LEDGERS = [("garbage", "is not an evaluation ledger"), ("folder", "is a folder, not an evaluation ledger"),
           ("other-schema", "ledger schema"), ("unwritable", "cannot write ledger")]


@needs_zoo
@pytest.mark.parametrize("kind, fragment", LEDGERS, ids=[k for k, _ in LEDGERS])
def test_a_bad_ledger_is_one_line_for_evaluate_and_plot(kind, fragment, sandbox, capsys):
    ledger = _ledger_case(sandbox, kind)
    before = snapshot(sandbox)
    refused(["evaluate", "pick_place", "--domain", "kinematic", "--sets", "1", "--episodes-per-set", "1", "--workers", "1",
             "--ledger", str(ledger)], capsys, fragment)
    if kind != "unwritable":
        refused(["plot", "success", "--domain", "kinematic", "--ledger", str(ledger)], capsys,
                "schema version" if kind == "other-schema" else fragment)
    assert snapshot(sandbox) == before


@needs_zoo
def test_a_ledger_in_a_missing_folder_is_refused_not_created(sandbox, capsys):
    refused(["evaluate", "pick_place", "--domain", "kinematic", "--sets", "1", "--ledger", "no/such/folder/eval.sqlite"],
            capsys, "the folder of ledger no/such/folder/eval.sqlite does not exist")
    assert not (sandbox / "no").exists()


def test_a_locked_ledger_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setattr(ledger_module, "LOCK_TIMEOUT_S", 0.1)
    meta = {"domain": "kinematic", "task": "pick_place", "plan": ["grasp", "lift"], "seed": 0, "episodes_per_set": 1}
    path = tmp_path / "eval.sqlite"
    Ledger(path, meta).close()
    holder = sqlite3.connect(path)
    holder.execute("BEGIN EXCLUSIVE")
    try:
        with pytest.raises(RetreadError, match="is locked by another process"):
            with Ledger(path, meta) as book:
                book.write([{"variant": "independent", "start": "grasp", "set_index": 0, "episode": 0, "seed": 1,
                             "steps": [], "total_steps": 0}], {})
    finally:
        holder.rollback()
        holder.close()


def test_reading_a_ledger_never_writes_it(tmp_path):
    meta = {"domain": "kinematic", "task": "pick_place", "plan": ["grasp", "lift"], "seed": 0, "episodes_per_set": 1}
    path = tmp_path / "eval.sqlite"
    Ledger(path, meta).close()
    before = snapshot(tmp_path)
    load_report(path)
    assert snapshot(tmp_path) == before
