"""Short ids of adapted zoo entries: where an entry and its run live (entries made before ids stay under their long
names), the id in the manifest, and the id accepted wherever a long name is. Hand-made zoos in temporary folders:
nothing is trained or simulated, the shipped zoo is never written."""

from __future__ import annotations

import hashlib
import json
import pathlib
import re
import shutil

import pytest
from rich.console import Console

import retread.cli as cli
from retread.adaptation.adapters import get_adapter, parse_context
from retread.adaptation.library import Library
from retread.domains import get_domain
from retread.domains.base import Domain
from retread.domains.training import adaptation_run_dir
from retread.errors import RetreadError
from retread.skills.zoo import ARTIFACTS, adapted_dir, entry_dir, publish, read_entry, resolve_variant, short_id

DOMAIN = get_domain("kinematic")
SHIPPED = DOMAIN.zoo_dir
LEGACY = "grasp__origin__reach-grasp"
CHAINED = "lift__origin__grasp__origin__reach-grasp-lift"  # made from an adapted upstream: names nest in names
# a fifth step of a plan: a folder cannot be named by it
TOO_LONG = "place__chain-finetune__" + "-".join(["reach__chain-finetune__reach-grasp-lift-carry"] * 6) + "-place"


def manifest(name: str, option: str, kind: str = "adapted", **extra) -> dict:
    return {"name": name, "option": option, "kind": kind, "steps": 100, "samples_to_convergence": 100,
            "converged": True, "success_own_origin": {"rate": 1.0, "low": 0.9, "high": 1.0, "n": 10}, "files": {},
            **extra}


def write_entry(path: pathlib.Path, data: dict) -> pathlib.Path:
    path.mkdir(parents=True)
    (path / "manifest.json").write_text(json.dumps(data))
    return path


@pytest.fixture
def zoo(tmp_path):
    """Independent reach and grasp, a legacy adapted grasp under its long name and one made since, under its id."""
    root = tmp_path / "zoo"
    for option in ("reach", "grasp", "lift"):
        write_entry(root / option, manifest(option, option, "independent"))
    write_entry(root / "adapted" / LEGACY, manifest(LEGACY, "grasp"))
    write_entry(root / "adapted" / short_id(CHAINED), manifest(CHAINED, "lift", id=short_id(CHAINED)))
    return root


def test_short_id_is_option_method_and_six_hex_of_the_long_name():
    digest = hashlib.sha256(LEGACY.encode("utf-8")).hexdigest()[:6]
    assert short_id(LEGACY) == f"grasp-origin-{digest}" == short_id(LEGACY)
    assert re.fullmatch(r"place-chain-finetune-[0-9a-f]{6}", short_id(TOO_LONG)) and "__" not in short_id(TOO_LONG)
    assert short_id(CHAINED) != short_id("lift__origin__grasp-lift")  # same option and method, another entry
    assert short_id("grasp") == "grasp" and short_id(short_id(LEGACY)) == short_id(LEGACY)


def test_a_legacy_entry_stays_under_its_long_name_and_is_found_by_either(zoo):
    legacy = zoo / "adapted" / LEGACY
    assert entry_dir(zoo, "grasp", LEGACY) == legacy and adapted_dir(zoo, LEGACY, True) == legacy
    assert resolve_variant(zoo, short_id(LEGACY)) == LEGACY
    library = Library.of(DOMAIN, zoo=zoo)
    assert library.has("grasp", short_id(LEGACY)) and library.entry("grasp", short_id(LEGACY)).path == legacy
    assert library.entry("grasp", LEGACY).id == short_id(LEGACY)  # from the name: a legacy manifest has no id


def test_a_legacy_partial_entry_is_replaced_from_its_own_folder(zoo):
    """Adapter.adapt publishes a resumed run that converged under adapted/, then removes the copy under partial/."""
    name = "carry__origin__lift-carry"
    partial = write_entry(zoo / "partial" / name, manifest(name, "carry", converged=False))
    assert entry_dir(zoo, "carry", name) == partial and adapted_dir(zoo, name, False) == partial
    assert adapted_dir(zoo, name, True) == zoo / "adapted" / short_id(name)


@pytest.mark.skipif(not (SHIPPED / "grasp" / "manifest.json").exists(), reason="kinematic zoo not trained")
def test_a_new_entry_is_published_under_its_id_with_the_id_in_its_manifest(zoo, tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    for artifact in ARTIFACTS:
        shutil.copyfile(SHIPPED / "grasp" / artifact, run_dir / artifact)
    shipped = read_entry(SHIPPED / "grasp", verify=False).manifest
    (run_dir / "report.json").write_text(json.dumps({
        "option": "grasp", "domain": "kinematic", "config": {"algo": "SAC", "seed": 0}, "steps": 400,
        "samples_to_convergence": None, "converged": False, "success": shipped["success_own_origin"],
        "curve": [], "wall_time_s": 1.0}))
    name = "grasp__origin__reach__origin-finetune__x-reach-grasp"
    entry = publish(run_dir, adapted_dir(zoo, name, False), {"name": name, "kind": "adapted", "method": "origin"})
    assert entry.path == zoo / "partial" / short_id(name) and entry.manifest["id"] == short_id(name) == entry.id
    assert entry_dir(zoo, "grasp", name) == entry.path
    assert Library.of(DOMAIN, zoo=zoo).entry("grasp", short_id(name)).name == name  # hashes verified
    independent = publish(run_dir, tmp_path / "lone", {"name": "grasp", "kind": "independent"}, force=True)
    assert "id" not in independent.manifest and independent.id == "grasp"


def test_a_name_too_long_for_a_folder_is_never_looked_for(zoo, tmp_path, monkeypatch):
    assert len(TOO_LONG.encode()) > 255
    monkeypatch.chdir(tmp_path)
    exists = pathlib.Path.exists

    def checked(path, *args, **kwargs):  # os.stat on such a name fails with ENAMETOOLONG
        assert all(len(part.encode()) <= 255 for part in path.parts), f"looked for {path}"
        return exists(path, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "exists", checked)
    assert entry_dir(zoo, "place", TOO_LONG) == zoo / "adapted" / short_id(TOO_LONG)
    assert adapted_dir(zoo, TOO_LONG, False) == zoo / "partial" / short_id(TOO_LONG)
    assert adaptation_run_dir(DOMAIN, TOO_LONG, 3) == pathlib.Path("runs", "kinematic", f"{short_id(TOO_LONG)}-seed3")
    assert not Library.of(DOMAIN, zoo=zoo).has("place", TOO_LONG)


def test_a_run_made_before_ids_is_resumed_from_its_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert adaptation_run_dir(DOMAIN, LEGACY, 0) == pathlib.Path("runs", "kinematic", f"{short_id(LEGACY)}-seed0")
    (tmp_path / "runs" / "kinematic" / f"{LEGACY}-seed0").mkdir(parents=True)
    assert adaptation_run_dir(DOMAIN, LEGACY, 0) == pathlib.Path("runs", "kinematic", f"{LEGACY}-seed0")
    assert adaptation_run_dir(DOMAIN, LEGACY, 1) == pathlib.Path("runs", "kinematic", f"{short_id(LEGACY)}-seed1")


def test_resolve_variant_round_trip_and_an_unknown_id(zoo):
    for name in (LEGACY, CHAINED):
        assert resolve_variant(zoo, short_id(name)) == name and resolve_variant(zoo, name) == name
    with pytest.raises(RetreadError, match=r"'grasp-origin-000000' is not the id.*`retread zoo list --domain kinematic`"):
        resolve_variant(zoo, "grasp-origin-000000", "kinematic")
    library = Library.of(DOMAIN, zoo=zoo)
    assert not library.has("grasp", "grasp-origin-000000")
    with pytest.raises(RetreadError, match="retread zoo list --domain kinematic"):
        library.entry("grasp", "grasp-origin-000000")


def test_a_context_given_by_ids_is_the_context_given_by_long_names(zoo):
    library = Library.of(DOMAIN, zoo=zoo)
    by_name = parse_context(library, f"reach,{LEGACY}")
    assert by_name == parse_context(library, f"reach, {short_id(LEGACY)}") == (("reach", None), ("grasp", LEGACY))
    assert parse_context(library, short_id(CHAINED), "--then") == (("lift", CHAINED),)
    adapter = get_adapter("origin")
    assert adapter.variant("lift", "carry", context=by_name) == "carry__origin__reach-grasp__origin__reach-grasp-lift-carry"
    with pytest.raises(RetreadError, match="'lfit', which domain 'kinematic' does not define"):
        parse_context(library, "reach,lfit")


def test_zoo_list_shows_each_adapted_entrys_id(zoo, monkeypatch, capsys):
    monkeypatch.setattr(Domain, "zoo_dir", property(lambda self: zoo))
    monkeypatch.setattr(cli, "console", Console(width=400))
    assert cli.main(["zoo", "list", "--domain", "kinematic"]) == 0
    rows = {line.split("│")[2].strip(): line.split("│")[3].strip() for line in capsys.readouterr().out.splitlines()
            if line.count("│") > 3 and "kinematic" in line}
    assert rows == {"reach": "", "grasp": "", "lift": "", LEGACY: short_id(LEGACY), CHAINED: short_id(CHAINED)}
