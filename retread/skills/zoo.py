"""The zoo: trained options shipped with their sets and a manifest of how they were made.

An entry is a folder ``zoo/<domain>/<option>/`` (independent options),
``zoo/<domain>/adapted/<id>/`` (converged adaptations) or
``zoo/<domain>/partial/<id>/`` (adaptations that used their budget without
converging: kept for their measurements and so that ``auto`` does not retry
them, but not package data; a larger ``--budget`` resumes one from its run's
checkpoint under ``runs/``), holding ``model.zip``, ``origin.npz``,
``result.npz``, ``episodes.npz``, ``config.yml`` and ``manifest.json``
(command, seed, steps, samples to convergence, success with interval, library
versions, SHA-256 of every file). Loading verifies the hashes.

An adaptation's name (:meth:`~retread.adaptation.adapters.Adapter.variant`) nests the names of the entries it
chains from and outgrows a folder name (255 bytes) a few steps into a plan, so its folder is named by its
:func:`short_id`; the manifest keeps the name, by which the code keys everything. Entries published before ids
stay in folders named by the name.
"""

from __future__ import annotations

import hashlib
import json
import platform
import shutil
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from retread.errors import RetreadError
from retread.skills.io import atomic_path, sha256_file, write_json_atomic
from retread.skills.samples import SampleSet

ADAPTED, PARTIAL = "adapted", "partial"  # the folders of converged and of unconverged adaptations
ARTIFACTS = ("model.zip", "origin.npz", "result.npz", "episodes.npz", "config.yml")
NAME_MAX = 255  # bytes in one folder name (Linux, macOS): os.stat fails with ENAMETOOLONG on a longer one
VERSIONED = ("retread", "robosuite", "mujoco", "stable-baselines3", "torch", "gymnasium", "numpy", "gtpyhop")


def library_versions() -> dict[str, str | None]:
    versions = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


@dataclass
class ZooEntry:
    path: Path
    manifest: dict

    @property
    def name(self) -> str:
        return self.manifest["name"]

    @property
    def id(self) -> str:
        """The short id a user may give in place of :attr:`name` (an independent option's is its name)."""
        return self.manifest.get("id") or short_id(self.name)

    @property
    def option(self) -> str:
        return self.manifest["option"]

    @property
    def regenerate(self) -> str:
        return self.manifest.get("command", "retread train")

    def verify(self) -> None:
        for name, digest in self.manifest["files"].items():
            file = self.path / name
            if not file.exists():
                raise RetreadError(f"zoo entry {self.path} is missing {name}; regenerate it with `{self.regenerate}`")
            if sha256_file(file) != digest:
                # the probe and practise commands read the entry, so they follow a regeneration, never replace it
                remake = " then ".join(f"`{command}`" for command in [self.regenerate, *(
                    self.manifest[part]["command"] for part in ("probes", "practised")
                    if name == "episodes.npz" and part in self.manifest)])
                raise RetreadError(
                    f"{file} does not match the SHA-256 in {self.path / 'manifest.json'} (corrupt or edited); "
                    f"restore it with `git checkout -- {file}` or regenerate it with {remake}"
                )

    def replace_set(self, kind: str, samples: SampleSet, **manifest_updates) -> "ZooEntry":
        """Swap in a new ``kind`` set, re-hash it and record how it was made in the manifest.

        Each of the two files is replaced atomically, not the pair: a crash between them leaves
        a hash mismatch, which :meth:`verify` reports with the command that remakes the set.
        """
        name = f"{kind}.npz"
        if samples.kind != kind or name not in self.manifest["files"]:
            raise RetreadError(f"cannot put a {samples.kind} set in place of {name} of {self.path}")
        samples.save(self.path / name)
        manifest = self.manifest | manifest_updates | {"files": self.manifest["files"] | {name: sha256_file(self.path / name)}}
        write_json_atomic(self.path / "manifest.json", manifest)
        self.manifest = manifest
        return self

    def sample_set(self, kind: str) -> SampleSet:
        samples = SampleSet.load(self.path / f"{kind}.npz", kind=kind, regenerate=self.regenerate)
        if len(samples) == 0:  # nothing downstream can reason about an option with no recorded episodes
            raise RetreadError(f"zoo entry {self.path} has an empty {kind} set (published from a run that finished no "
                               f"episode); restore it with `git checkout -- {self.path}` or regenerate it with `{self.regenerate}`")
        return samples

    def model(self, *, observation_space=None, action_space=None, env=None):
        from retread.skills.checkpoint import load_model

        return load_model(
            self.path / "model.zip",
            self.manifest.get("algo", "SAC"),
            env=env,
            observation_space=observation_space,
            action_space=action_space,
            regenerate=self.regenerate,
        )


def short_id(name: str) -> str:
    """``<option>-<method>-<6 hex of SHA-256 of name>`` for an adaptation's long ``name``, which holds ``__``; any
    other name (an independent option, or an id already) as it is."""
    if "__" not in name:
        return name
    option, method = name.split("__")[:2]
    return f"{option}-{method}-{hashlib.sha256(name.encode()).hexdigest()[:6]}"


def named_dir(parent: Path, name: str, suffix: str = "") -> Path:
    """``parent/<name><suffix>`` if that folder exists (made before ids: it stays where it is), else
    ``parent/<short id><suffix>``. A folder name over :data:`NAME_MAX` bytes is never looked for: it cannot exist,
    and os.stat raises ENAMETOOLONG on it."""
    legacy = f"{name}{suffix}"
    if len(legacy.encode()) <= NAME_MAX and (parent / legacy).exists():
        return parent / legacy
    return parent / f"{short_id(name)}{suffix}"


def entry_dir(root: Path, option: str, variant: str | None = None) -> Path:
    """Where ``option`` (or its adapted ``variant``, by its long name) lives in the zoo at ``root``; an adaptation
    in neither folder is looked for under ``adapted/``."""
    if variant is None:
        return root / option
    for folder in (ADAPTED, PARTIAL):
        path = named_dir(root / folder, variant)
        if (path / "manifest.json").exists():
            return path
    return named_dir(root / ADAPTED, variant)


def adapted_dir(root: Path, variant: str, converged: bool) -> Path:
    """Where an adaptation is published: under ``adapted/`` if it converged, else under ``partial/``."""
    return named_dir(root / (ADAPTED if converged else PARTIAL), variant)


def adapted_manifests(root: Path) -> list[Path]:
    """The ``manifest.json`` of every adaptation in the zoo at ``root``, converged or not, by name."""
    return sorted((m for folder in (ADAPTED, PARTIAL) for m in (Path(root) / folder).glob("*/manifest.json")),
                  key=lambda m: m.parent.name)


def resolve_variant(root: Path, variant: str, domain: str | None = None) -> str:
    """The long name of the adapted entry of the zoo at ``root`` that a user named by ``variant``, its long name or
    its id: the code keys variants, caches and contexts by the long name, whichever form was typed."""
    if "__" in variant:
        return variant
    for manifest in adapted_manifests(root):
        entry = read_entry(manifest.parent, verify=False)
        if entry.id == variant:
            return entry.name
    domain = domain or Path(root).name
    raise RetreadError(f"{variant!r} is not the id of an adapted entry in {root}; `retread zoo list --domain {domain}` "
                       "lists each entry's id")


def locate_entry(root: Path, option: str, variant: str | None, domain: str) -> Path:
    """:func:`entry_dir`, or an error naming the command that trains the entry if it is absent."""
    path = entry_dir(root, option, variant)
    if not (path / "manifest.json").exists():
        if variant is None:
            raise RetreadError(f"no trained option {option!r} in {root}; train it with `retread train {option} --domain {domain}`")
        raise RetreadError(f"no adapted option {variant!r} in {root / ADAPTED} or {root / PARTIAL}; make it with `retread adapt UPSTREAM "
                           f"DOWNSTREAM --method METHOD --domain {domain}` (`retread zoo list --domain {domain}` lists the entries)")
    return path


def read_entry(path: Path, verify: bool = True) -> ZooEntry:
    manifest_path = Path(path) / "manifest.json"
    if not manifest_path.exists():
        raise RetreadError(f"{path} has no manifest.json: it is not a zoo entry")
    try:
        manifest = json.loads(manifest_path.read_text())
    except json.JSONDecodeError as exc:
        raise RetreadError(f"{manifest_path} is corrupt ({exc}); restore it with `git checkout -- {manifest_path}`") from None
    entry = ZooEntry(Path(path), manifest)
    if verify:
        entry.verify()
    return entry


def list_entries(root: Path) -> list[ZooEntry]:
    root = Path(root)
    if not root.exists():
        return []
    return [read_entry(p.parent, verify=False) for p in sorted(root.rglob("manifest.json"))]


def _percent(success: dict) -> str:
    return f"{100 * success['rate']:.1f}%"


def check_publishable(run_dir: Path, dest: Path, report: dict, kind: str | None, force: bool) -> None:
    """Refuse what would lower the zoo: an empty run always; without ``force`` an independent option that did not
    converge (the plan runs it as if trained; an adapted one is kept as partial, never used as converged) and a
    run that measures below the entry at ``dest`` (or did not converge where the entry did)."""
    kept = f"the run is kept in {run_dir}, nothing in the zoo was changed"
    for name in ("origin.npz", "result.npz"):
        if len(SampleSet.load(run_dir / name)) == 0:
            raise RetreadError(f"{run_dir / name} holds no episodes: there is nothing to publish to {dest}; "
                               f"train the run longer ({kept})")
    if force:
        return
    ran = f"{run_dir} ran {report['steps']} steps, own-origin success {_percent(report['success'])}"
    if kind == "independent" and not report["converged"]:
        raise RetreadError(f"{ran} and did not converge: not published to {dest} ({kept}); resume it with more steps "
                           "(--resume --steps), or pass --force to publish it anyway")
    if (dest / "manifest.json").exists():
        old = read_entry(dest, verify=False).manifest
        if report["success"]["rate"] < old["success_own_origin"]["rate"] or (old["converged"] and not report["converged"]):
            state = "converged" if old["converged"] else "not converged"
            raise RetreadError(f"{ran}{'' if report['converged'] else ', not converged'}: below the entry it would replace "
                               f"({dest}: {_percent(old['success_own_origin'])}, {state}), not published ({kept}); "
                               "pass --force to replace the entry anyway")


def publish(run_dir: Path, dest: Path, manifest: dict, *, force: bool = False) -> ZooEntry:
    """Copy a finished run's artifacts into ``dest`` (no replay buffer) and write its manifest.

    Refused (see :func:`check_publishable`) if it would lower the zoo, unless ``force``.
    """
    run_dir, dest = Path(run_dir), Path(dest)
    report = json.loads((run_dir / "report.json").read_text())
    check_publishable(run_dir, dest, report, manifest.get("kind"), force)
    dest.mkdir(parents=True, exist_ok=True)
    files = {}
    for name in ARTIFACTS:
        with atomic_path(dest / name) as tmp:
            shutil.copyfile(run_dir / name, tmp)
        files[name] = sha256_file(dest / name)
    full = {
        "option": report["option"],
        "domain": report["domain"],
        "algo": report["config"]["algo"],
        "seed": report["config"]["seed"],
        "steps": report["steps"],
        "samples_to_convergence": report["samples_to_convergence"],
        "converged": report["converged"],
        "success_own_origin": report["success"],
        "curve": report["curve"],
        "wall_time_s": report["wall_time_s"],
        "versions": library_versions(),
        **manifest,
        "files": files,
    }
    full.setdefault("name", full["option"])
    if full.get("kind") == "adapted":
        full["id"] = short_id(full["name"])
    write_json_atomic(dest / "manifest.json", full)
    return ZooEntry(dest, full)
