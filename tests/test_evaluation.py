"""The evaluation harness (paper Sec. V.C): prefixes, seeds, the ledger (resume, refusal), backends, figures.

Runs on a temporary copy of the zoo options it needs (never the shipped folder, which training may be writing),
with tiny sets; tests needing zoo options that are not trained yet are skipped.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
from types import SimpleNamespace

import numpy as np
import pytest

import retread.experiments.evaluation.backends as backends
import retread.experiments.evaluation.protocol as protocol
from retread.cli import main
from retread.domains import get_domain
from retread.errors import RetreadError
from retread.experiments import figures
from retread.experiments.evaluation.ledger import Ledger
from retread.experiments.evaluation.protocol import (
    EvaluationReport,
    contiguous_sequences,
    episode_seed,
    evaluate,
    load_report,
    prefix_success,
)
from retread.planning.predict import predict
from retread.skills.zoo import short_id
from tiny import tiny_config

DOMAIN = "kinematic"
SHIPPED = get_domain(DOMAIN).zoo_dir
PLAN = ("reach", "grasp", "lift", "carry", "place")
CHAIN = ("grasp", "lift")  # the cheapest adjacent pair: short horizons, composable


def trained(*options: str) -> bool:
    return all((SHIPPED / o / "manifest.json").exists() for o in options)


needs_chain = pytest.mark.skipif(not trained(*CHAIN), reason="kinematic grasp/lift not trained yet")
needs_plan = pytest.mark.skipif(not trained(*PLAN), reason="kinematic zoo not fully trained yet")


def copy_zoo(dest, options):
    for option in options:
        shutil.copytree(SHIPPED / option, dest / option)
    return dest


@pytest.fixture(scope="module")
def zoo(tmp_path_factory):
    if not trained(*CHAIN):
        pytest.skip("kinematic grasp/lift not trained yet")
    return copy_zoo(tmp_path_factory.mktemp("zoo"), CHAIN)


def run(zoo, ledger, **kw):
    kw = {"domain": "kinematic", "chain": CHAIN, "sets": 2, "episodes_per_set": 3, "seed": 7, "workers": 1, "zoo": zoo,
          "ledger": ledger, **kw}
    return evaluate(**kw)


def keyed(rows):
    return [(r["variant"], r["start"], r["set_index"], r["episode"], r["seed"], r["steps"], r["total_steps"]) for r in rows]


def ledger_rows(path):
    with Ledger(path) as book:
        return book.rows()


# --- pure pieces -------------------------------------------------------------


def test_prefix_success_from_recorded_outcomes():
    ok, bad = {"success": True}, {"success": False}
    assert prefix_success([ok, ok, ok], 3) == [True, True, True]
    assert prefix_success([ok, bad], 4) == [True, False, False, False]  # stopped at the failure: the rest not reached
    assert prefix_success([bad], 3) == [False, False, False]
    assert prefix_success([], 2) == [False, False]
    assert prefix_success([ok, ok], 2) == [True, True]


def test_sequences_are_contiguous_by_length_then_start():
    seqs = contiguous_sequences(PLAN)
    assert len(seqs) == 10 and seqs[:4] == [(0, 2), (1, 2), (2, 2), (3, 2)] and seqs[-1] == (0, 5)
    assert [k for _, k in seqs] == sorted(k for _, k in seqs)


def test_episode_seeds_are_deterministic_and_distinct():
    a = episode_seed(0, "independent", "reach", 3, 4)
    assert a == episode_seed(0, "independent", "reach", 3, 4)
    others = {episode_seed(0, "origin", "reach", 3, 4), episode_seed(1, "independent", "reach", 3, 4),
              episode_seed(0, "independent", "grasp", 3, 4), episode_seed(0, "independent", "reach", 4, 3)}
    assert a not in others and len(others) == 4


# --- the ledger ------------------------------------------------------------------------


META = {"domain": DOMAIN, "task": "pick_place", "plan": list(CHAIN), "seed": 0, "episodes_per_set": 2}
MODELS = {"grasp": {"entry": "grasp", "variant": None, "sha256": "a" * 64},
          "lift": {"entry": "lift", "variant": None, "sha256": "b" * 64}}


def synthetic_rows(set_index, outcomes, start="grasp"):
    return [{"variant": "independent", "start": start, "set_index": set_index, "episode": e, "seed": 100 * set_index + e,
             "steps": [{"option": o, "success": s, "reason": "term" if s else "horizon", "steps": 5} for o, s in steps],
             "total_steps": 5 * len(steps)} for e, steps in enumerate(outcomes)]


def test_ledger_round_trip_and_no_double_counting(tmp_path):
    path = tmp_path / "eval.sqlite"
    with Ledger(path, META) as book:
        assert book.write(synthetic_rows(0, [[("grasp", True), ("lift", True)], [("grasp", False)]]), MODELS) == 2
        assert book.write(synthetic_rows(1, [[("grasp", True), ("lift", False)], [("grasp", True), ("lift", True)]]), MODELS) == 2
        assert book.write(synthetic_rows(1, [[("grasp", False)], [("grasp", False)]]), MODELS) == 0  # keys present: ignored
        assert book.count() == 4
    rows = ledger_rows(path)
    assert rows[0]["models"] == MODELS and rows[0]["steps"][1] == {"option": "lift", "success": True, "reason": "term", "steps": 5}
    report = load_report(path)
    (row,) = report.rows()
    assert row["sequence"] == "grasp-lift" and row["n_sets"] == 2 and row["n_episodes"] == 4 and row["successes"] == 2
    assert row["mean"] == pytest.approx(0.5) and row["std"] == pytest.approx(0.0)
    assert 0 < row["wilson_low"] < 0.5 < row["wilson_high"] < 1
    assert report.table()["grasp-lift"]["independent"] == row


def test_ledger_refuses_other_meta_schema_and_models(tmp_path):
    path = tmp_path / "eval.sqlite"
    with Ledger(path, META) as book:
        book.write(synthetic_rows(0, [[("grasp", True), ("lift", True)]] * 2), MODELS)
    with pytest.raises(RetreadError, match="refused, not mixed"):
        Ledger(path, {**META, "domain": "kinova3"})
    with pytest.raises(RetreadError, match="refused, not mixed"):
        Ledger(path, {**META, "task": "open_door"})
    with Ledger(path, META) as book:  # the same meta opens
        with pytest.raises(RetreadError, match="changed since.*new ledger path"):
            book.check_models("independent", {**MODELS, "lift": {**MODELS["lift"], "sha256": "c" * 64}})
        book.check_models("independent", MODELS)
    db = sqlite3.connect(path)
    db.execute("UPDATE meta SET value = ? WHERE key = 'retread_version'", (json.dumps("0.0.1"),))
    db.commit()
    with pytest.raises(RetreadError, match="retread_version.*refused, not mixed"):
        Ledger(path, META)
    db.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    db.commit()
    db.close()
    with pytest.raises(RetreadError, match="schema version 99.*refused, not mixed"):
        Ledger(path, META)
    with pytest.raises(RetreadError, match="schema version"):
        load_report(path)
    with pytest.raises(RetreadError, match="no evaluation ledger"):
        load_report(tmp_path / "missing.sqlite")


# --- running -------------------------------------------------------------------------


@needs_chain
def test_resume_runs_only_missing_sets(zoo, tmp_path):
    path = tmp_path / "eval.sqlite"
    first = run(zoo, path, sets=2)
    assert first.ran == 2 and len(ledger_rows(path)) == 6
    again = run(zoo, path, sets=2)
    assert again.ran == 0 and again.rows() == first.rows()
    calls = []
    third = run(zoo, path, sets=3, progress=lambda done, total: calls.append((done, total)))
    assert third.ran == 1 and calls[-1] == (1, 1)
    rows = ledger_rows(path)
    keys = [(r["variant"], r["start"], r["set_index"], r["episode"]) for r in rows]
    assert len(rows) == 9 and len(set(keys)) == 9 and {r["set_index"] for r in rows} == {0, 1, 2}
    assert third.rows()[0]["n_sets"] == 3 and load_report(path).rows() == third.rows()
    assert load_report(path, sets=2).rows() == first.rows()
    with pytest.raises(RetreadError, match="refused, not mixed"):
        run(zoo, path, seed=8)  # another base seed is another experiment
    with pytest.raises(RetreadError, match="refused, not mixed"):
        run(zoo, path, episodes_per_set=4)


@needs_chain
def test_same_seed_same_rows_and_pool_matches_in_process(zoo, tmp_path):
    one = run(zoo, tmp_path / "a.sqlite")
    again = run(zoo, tmp_path / "b.sqlite")
    pooled = run(zoo, tmp_path / "c.sqlite", workers=2)
    a, b, c = (keyed(ledger_rows(tmp_path / f"{x}.sqlite")) for x in "abc")
    assert a == b == c and len(a) == 6
    assert one.rows() == again.rows() == pooled.rows()
    other = run(zoo, tmp_path / "d.sqlite", seed=8)
    assert [r[4] for r in keyed(ledger_rows(tmp_path / "d.sqlite"))] != [r[4] for r in a]
    steps = ledger_rows(tmp_path / "a.sqlite")[0]
    assert steps["models"]["grasp"]["sha256"] == json.loads((zoo / "grasp" / "manifest.json").read_text())["files"]["model.zip"]
    assert other.ran == 2


def test_unknown_variant_and_backend_say_did_you_mean(tmp_path):
    with pytest.raises(RetreadError, match="did you mean 'origin'"):
        evaluate(variants=["orign"], ledger=tmp_path / "x.sqlite")
    with pytest.raises(RetreadError, match="did you mean 'local'"):
        evaluate(backend="locl", ledger=tmp_path / "x.sqlite")
    assert main(["evaluate", "pick_place", "--variants", "independent,rm-centroi", "--ledger", str(tmp_path / "x.sqlite")]) == 2


def force_not_composable(monkeypatch):
    """Make the oracle call every pair not composable, so that every variant needs adaptations."""
    real = protocol._pair_predictions

    def not_composable(library, plan):
        pairs = real(library, plan)
        for pair in pairs:
            pair.verdict = "not composable"
        return pairs

    monkeypatch.setattr(protocol, "_pair_predictions", not_composable)


@needs_chain
def test_missing_adaptation_names_retread_adapt(zoo, tmp_path, monkeypatch):
    force_not_composable(monkeypatch)
    with pytest.raises(RetreadError, match=r"`retread adapt grasp lift --method origin --budget 1234 --seed 0 --domain kinematic`.*--train-missing"):
        run(zoo, tmp_path / "e.sqlite", variants=["independent", "origin"], budget=1234)
    with pytest.raises(RetreadError, match=r"retread adapt grasp lift --method rm-density"):
        run(zoo, tmp_path / "e.sqlite", variants=["rm-density"])
    assert not (tmp_path / "e.sqlite").exists()  # refused before anything ran


@pytest.mark.skipif(not trained("carry", "place"), reason="kinematic carry/place not trained yet")
def test_adapted_variant_starts_from_its_origin_set(tmp_path, monkeypatch):
    import retread.adaptation.adapters as adapters_module

    zoo = copy_zoo(tmp_path / "zoo", ("carry", "place"))
    force_not_composable(monkeypatch)
    monkeypatch.setattr(adapters_module, "option_config", tiny_config)
    monkeypatch.chdir(tmp_path)  # the adaptation's run directory goes under runs/ here
    kw = {"chain": ("carry", "place"), "variants": ["rm-centroid"], "budget": 400, "sets": 1, "log": lambda _: None}
    first = run(zoo, tmp_path / "a.sqlite", train_missing=True, **kw)
    variant = "carry__rm-centroid__carry-place"
    manifest_path = zoo / "partial" / short_id(variant) / "manifest.json"
    assert manifest_path.exists()  # trained because it was missing; not converged, so published under partial/
    assert first.models["rm-centroid"]["carry"]["variant"] is None  # not converged: never used
    manifest = json.loads(manifest_path.read_text())
    manifest_path.write_text(json.dumps({**manifest, "converged": True}))  # pretend it converged
    second = run(zoo, tmp_path / "b.sqlite", **kw)  # cached now: no --train-missing needed
    assert second.models["rm-centroid"]["carry"] == {"entry": variant, "variant": variant,
                                                     "sha256": manifest["files"]["model.zip"]}
    rows = ledger_rows(tmp_path / "b.sqlite")
    assert len(rows) == 3 and all(r["steps"][0]["option"] == "carry" for r in rows)
    with pytest.raises(RetreadError, match="changed since.*new ledger path"):
        run(zoo, tmp_path / "a.sqlite", **kw)  # a.sqlite holds rm-centroid rows measured with the independent carry


def test_ray_backend_is_named_when_missing(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray":
            raise ImportError("no ray")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    task = backends.SetTask(DOMAIN, None, "independent", "grasp", 0, (), ((0, 1),))
    with pytest.raises(RetreadError, match=r"pip install 'retread\[ray\]'"):
        backends.run_ray([task], 1, None, lambda rows: None)


@needs_chain
def test_ray_backend_matches_local(zoo, tmp_path):
    ray = pytest.importorskip("ray")
    local = run(zoo, tmp_path / "local.sqlite")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = run(zoo, tmp_path / "ray.sqlite", backend="ray", workers=2)
    finally:
        ray.shutdown()
    assert keyed(ledger_rows(tmp_path / "ray.sqlite")) == keyed(ledger_rows(tmp_path / "local.sqlite"))
    assert remote.rows() == local.rows()


@needs_plan
def test_full_plan_gives_every_contiguous_sequence(tmp_path):
    zoo = copy_zoo(tmp_path / "zoo", PLAN)
    report = evaluate(domain="kinematic", sets=1, episodes_per_set=2, workers=1, zoo=zoo, ledger=tmp_path / "full.sqlite")
    rows = report.rows()
    assert [r["sequence"] for r in rows][:4] == ["reach-grasp", "grasp-lift", "lift-carry", "carry-place"]
    assert rows[-1]["sequence"] == "reach-grasp-lift-carry-place" and len(rows) == 10
    assert len(ledger_rows(tmp_path / "full.sqlite")) == 4 * 2  # one chain per start option serves every prefix
    by = report.table()
    # a longer sequence with the same start can never succeed more often than its prefix
    assert by["reach-grasp-lift"]["independent"]["successes"] <= by["reach-grasp"]["independent"]["successes"]
    # calibration: predictions (shipped zoo) against the ledger's pair and prefix rows
    assert main(["plot", "calibration", "--domain", "kinematic", "--ledger", str(tmp_path / "full.sqlite"), "--out", str(tmp_path / "cal.png")]) == 0
    assert_written(tmp_path / "cal.png")
    labels = [line.split(",")[0] for line in (tmp_path / "cal.csv").read_text().splitlines()[1:]]
    assert labels[:4] == ["reach-grasp", "grasp-lift", "lift-carry", "carry-place"] and labels[-1] == "reach-grasp-lift-carry-place"


# --- figures -------------------------------------------------------------------------


def synthetic_report():
    rng = np.random.default_rng(0)
    outcomes = {}
    for variant in ("independent", "origin"):
        for start in range(len(PLAN) - 1):
            outcomes[(variant, start)] = {
                s: [prefix_success([{"success": bool(x)} for x in rng.random(len(PLAN) - start) < 0.8], len(PLAN) - start)
                    for _ in range(4)] for s in range(3)}
    return EvaluationReport("pick_place", DOMAIN, list(PLAN), 4, ["independent", "origin"], outcomes)


def assert_written(png):
    assert png.exists() and png.stat().st_size > 1000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = png.with_suffix(".csv")
    assert table.exists() and len(table.read_text().splitlines()) >= 2


def test_success_bars_and_report_csv(tmp_path):
    report = synthetic_report()
    png = figures.success_bars(report, tmp_path / "fig9.png")
    assert_written(png)
    assert "reach-grasp-lift-carry-place" in png.with_suffix(".csv").read_text()
    out = report.to_csv(tmp_path / "table.csv")
    assert len(out.read_text().splitlines()) == 1 + 2 * 10
    assert "reach-grasp" in str(report)


def test_training_samples_bars_from_manifests(tmp_path):
    for name, manifest in {
        "reach": {"kind": "independent", "option": "reach", "samples_to_convergence": 20000, "steps": 24000, "converged": True},
        "adapted/grasp__origin__reach-grasp": {"kind": "adapted", "option": "grasp", "method": "origin", "pair": ["reach", "grasp"],
                                                "samples_to_convergence": 8000, "steps": 12000, "converged": True},
        "adapted/reach__rm-centroid__reach-grasp": {"kind": "adapted", "option": "reach", "method": "rm-centroid",
                                                    "pair": ["reach", "grasp"], "samples_to_convergence": None, "steps": 50000,
                                                    "converged": False},
        "adapted/carry__rm-support__lift-carry-place": {"kind": "adapted", "option": "carry", "method": "rm-support",
                                                        "pair": ["carry", "place"], "context": ["lift", None],
                                                        "samples_to_convergence": 9000, "steps": 9000, "converged": True},
        "adapted/place__origin__carry__rm-support__lift-carry-place-place": {
            "kind": "adapted", "option": "place", "method": "origin", "pair": ["carry", "place"],
            "upstream_variant": "carry__rm-support__lift-carry-place", "samples_to_convergence": 7000, "steps": 7000,
            "converged": True},
        "adapted/carry__origin__lift-carry": {"kind": "adapted", "option": "carry", "method": "origin", "pair": ["lift", "carry"],
                                              "samples_to_convergence": 5000, "steps": 5000, "converged": True},
        "adapted/place__origin__carry__origin__lift-carry-place": {
            "kind": "adapted", "option": "place", "method": "origin", "pair": ["carry", "place"],
            "upstream_variant": "carry__origin__lift-carry", "samples_to_convergence": 6000, "steps": 6000, "converged": True},
    }.items():
        (tmp_path / "zoo" / name).mkdir(parents=True)
        (tmp_path / "zoo" / name / "manifest.json").write_text(json.dumps(manifest))
    adapted = tmp_path / "zoo" / "adapted"
    library = SimpleNamespace(  # the Library methods the labels need
        root=tmp_path / "zoo", has=lambda option, variant: (adapted / variant / "manifest.json").exists(),
        entry=lambda option, variant: SimpleNamespace(manifest=json.loads((adapted / variant / "manifest.json").read_text())))
    png = figures.training_samples_bars(library, tmp_path / "fig10.png")
    assert_written(png)
    text = png.with_suffix(".csv").read_text()
    assert "rm-centroid" in text and "50000" in text and "False" in text
    # pairs as the plan runs them: after the option before the upstream, and chained from an adapted upstream
    assert "lift→carry→place,rm-support" in text and "lift→carry[rm-support]→place,origin" in text
    assert "lift→carry[origin]→place,origin" in text  # chained from a downstream repair: no option is dropped


def test_scatter_and_calibration_from_synthetic_sets(tmp_path):
    rng = np.random.default_rng(1)
    yaw = rng.uniform(-np.pi, np.pi, 50)
    quat = np.column_stack([np.cos(yaw / 2), np.zeros(50), np.zeros(50), np.sin(yaw / 2)])
    groups = {"reach result": (rng.normal(size=(50, 3)), quat), "grasp origin": (rng.normal(size=(50, 3)) + 1, quat)}
    png = figures.scatter_sets(groups, tmp_path / "sets.png", goals={"RM-Centroid": (np.ones(3), quat[0])})
    assert_written(png)
    assert "goal:RM-Centroid" in png.with_suffix(".csv").read_text()
    assert np.allclose(np.linalg.norm(figures.quat_x_axis(quat), axis=1), 1)
    png = figures.calibration([("reach-grasp", 0.1, {"rate": 0.05, "low": 0.01, "high": 0.2, "n": 40}),
                               ("grasp-lift", 0.9, {"rate": 0.95, "low": 0.85, "high": 0.99, "n": 40})], tmp_path / "cal.png")
    assert_written(png)


@needs_chain
def test_sets_scatter_on_the_zoo(zoo, tmp_path):
    from retread.adaptation.library import Library

    png = figures.sets_scatter(Library.of(DOMAIN, zoo=zoo), "grasp", "lift", tmp_path / "grasp-lift.png")
    assert_written(png)
    text = png.with_suffix(".csv").read_text()
    assert "grasp result" in text and "lift origin" in text and "goal:RM-Density" in text


@needs_chain
def test_plot_cli_reads_a_ledger(zoo, tmp_path):
    path = tmp_path / "eval.sqlite"
    run(zoo, path, sets=1)
    assert main(["plot", "success", "--domain", "kinematic", "--ledger", str(path), "--out", str(tmp_path / "s.png")]) == 0
    assert_written(tmp_path / "s.png")
    assert main(["plot", "sets"]) == 2
    assert main(["plot", "succes"]) == 2


@needs_chain
def test_ray_reruns_a_set_whose_worker_died(zoo, tmp_path):
    """A worker killed mid-set loses only that set: Ray runs it again and nothing is counted twice."""
    ray = pytest.importorskip("ray")
    sha = {o: json.loads((zoo / o / "manifest.json").read_text())["files"]["model.zip"] for o in CHAIN}
    chain = tuple((o, None, sha[o]) for o in CHAIN)
    tasks = [backends.SetTask(DOMAIN, str(zoo), "independent", CHAIN[0], i, chain, ((0, 11 + i), (1, 21 + i)), True)
             for i in range(2)]
    marker = tmp_path / "worker-died"

    def dies_once(task):
        import os

        if task.set_index == 0 and not marker.exists():
            marker.touch()
            os._exit(1)  # the worker process dies in the middle of its set
        return backends.run_set(task)

    results = []
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        backends.run_ray(tasks, 2, None, results.append, work=dies_once)
    finally:
        ray.shutdown()
    assert marker.exists()
    assert sorted((r["set_index"], r["episode"]) for rows in results for r in rows) == [(0, 0), (0, 1), (1, 0), (1, 1)]
    backends.run_local(tasks[:1], 1, results.append)
    assert results[-1] == next(rows for rows in results if rows[0]["set_index"] == 0)  # the rerun is the same set


@pytest.mark.skipif(not (SHIPPED / "adapted" / "grasp__origin-finetune__reach-grasp" / "manifest.json").exists(),
                    reason="the reach -> grasp repair is not shipped")
def test_auto_variant_runs_the_shipped_repairs_and_names_missing_ones(tmp_path):
    zoo = copy_zoo(tmp_path / "zoo", ("reach", "grasp"))
    kw = dict(domain="kinematic", chain=("reach", "grasp"), variants=("auto",), sets=1, episodes_per_set=2, seed=7,
              workers=1, zoo=zoo)
    # without a cached repair, auto names the adapter it would train (the best predicted gain per sample)
    with pytest.raises(RetreadError, match=r"variant 'auto' needs adaptations .*`retread adapt reach grasp --method origin-finetune"):
        evaluate(ledger=tmp_path / "a.sqlite", **kw)
    name = "grasp__origin-finetune__reach-grasp"
    shutil.copytree(SHIPPED / "adapted" / name, zoo / "adapted" / name)
    report = evaluate(ledger=tmp_path / "b.sqlite", **kw)
    assert report.models["auto"]["grasp"]["variant"] == name
    # the calibration of what was evaluated: predicted with the adapted entries the ledger recorded for auto
    assert main(["plot", "calibration", "--domain", "kinematic", "--variant", "auto", "--ledger", str(tmp_path / "b.sqlite"),
                 "--out", str(tmp_path / "cal-auto.png")]) == 0
    repaired = predict("pick_place", "kinematic", variants={"grasp": name}).pairs[0].predicted_success
    row = (tmp_path / "cal-auto.csv").read_text().splitlines()[1].split(",")
    assert row[0] == "reach-grasp" and float(row[1]) == pytest.approx(repaired)
