"""The command line: bad input is one line and exit code 2; predict-only needs no simulator."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from retread.cli import main
from retread.domains import get_domain

KINEMATIC_ZOO = get_domain("kinematic").zoo_dir
needs_zoo = pytest.mark.skipif(not (KINEMATIC_ZOO / "place" / "manifest.json").exists(), reason="kinematic zoo not trained")


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["predict", "pick_plce"], "did you mean 'pick_place'"),
        (["predict", "pick_place", "--estimator", "coverge"], "did you mean 'coverage'"),
        (["predict", "pick_place", "--domain", "kinematc"], "did you mean 'kinematic'"),
        (["run", "pick_place", "--method", "orgin"], "did you mean"),
        (["train", "rech"], "did you mean 'reach'"),
        (["probe", "plac", "--domain", "kinematic"], "did you mean 'place'"),
        (["measure-plan", "--domain", "kinematic", "--variants", "grsp=x"], "did you mean 'grasp'"),
        (["measure-plan", "--domain", "kinematic", "--variants", "grasp"], "name the entry, as option=entry"),
        (["measure-plan", "--domain", "kinematic", "--episodes", "0"], "--episodes must be a whole number"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, fragment, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and fragment in err


@needs_zoo
def test_predict_json_is_deterministic(capsys):
    assert main(["predict", "pick_place", "--domain", "kinematic", "--json", "--seed", "4"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert main(["predict", "pick_place", "--domain", "kinematic", "--json", "--seed", "4"]) == 0
    assert json.loads(capsys.readouterr().out) == first
    assert first["plan"] == ["reach(cup)", "grasp(cup)", "lift(cup)", "carry(cup, target)", "place(cup, target)"]
    assert 0.0 <= first["interval"][0] <= first["predicted_success"] <= first["interval"][1] <= 1.0
    assert {p["verdict"] for p in first["pairs"]} <= {"composable", "not composable", "unknown"}


@needs_zoo
def test_predict_value_estimator_is_a_column_and_gives_the_sequence(capsys):
    from retread.composability.oracle import ESTIMATORS

    assert main(["predict", "pick_place", "--domain", "kinematic", "--estimator", "value", "--json"]) == 0
    pairs = json.loads(capsys.readouterr().out)["pairs"]
    assert all(p["estimator"] == "value" and list(p["estimates"]) == list(ESTIMATORS) for p in pairs)
    assert main(["predict", "pick_place", "--domain", "kinematic", "--estimator", "value"]) == 0
    table = capsys.readouterr().out
    assert "value" in table and "predicted sequence success (value, a priori)" in table


@needs_zoo
@pytest.mark.parametrize("estimator", ["competence", "value"])
def test_predict_constructs_no_simulator(estimator):
    """Predict-only imports neither the simulators' physics nor the RL stack."""
    code = (
        f"import sys; from retread.planning.predict import predict; predict('pick_place', 'kinematic', estimator={estimator!r}); "
        "bad = [m for m in ('mujoco', 'robosuite', 'torch', 'stable_baselines3') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@needs_zoo
def test_a_warm_prediction_loads_no_scikit_learn(tmp_path):
    """Its fits come from the cache: importing scikit-learn alone would be a second of a 3-second budget."""
    code = ("import sys; from retread.planning.predict import predict; predict('pick_place', 'kinematic'); "
            "print('sklearn' in sys.modules)")
    env = {**os.environ, "RETREAD_CACHE_DIR": str(tmp_path)}
    runs = [subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, env=env).stdout.split()[-1]
            for _ in range(2)]
    assert runs == ["True", "False"]  # the cold one fits


def test_missing_zoo_names_the_train_command(tmp_path):
    from retread.adaptation.library import Library
    from retread.errors import RetreadError

    library = Library.of("kinematic", zoo=tmp_path)
    with pytest.raises(RetreadError, match="retread train reach --domain kinematic"):
        library.record("reach")


def test_help_names_what_the_registries_hold_and_costs_only_when_shown():
    """--domain, --method and --variants list the registered domains and adapters; a command that shows no help
    imports neither the adapters' layers nor the RL stack to list them."""
    code = (
        "import sys; from retread.cli import main; main(sys.argv[1:]); "
        "print([m for m in ('sklearn', 'scipy', 'torch', 'robosuite') if m in sys.modules], file=sys.stderr)"
    )

    def cli(*argv):
        done = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                              env={**os.environ, "COLUMNS": "1000"})
        return done.stdout, done.stderr.strip().splitlines()[-1]

    from retread.adaptation.adapters import ADAPTERS
    from retread.domains import domain_names

    train, loaded = cli("train", "--help")
    assert all(f"{name} (" in train or f"{name}," in train for name in domain_names()) and loaded == "[]"
    adapt, _ = cli("adapt", "--help")
    evaluate, _ = cli("evaluate", "--help")
    for name in ADAPTERS:
        assert name in adapt and name in evaluate
    assert cli("zoo")[1] == "[]"
