"""Wire a domain's option envs into the generic trainer, and publish to the zoo."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from retread.defaults import RUNS_DIR
from retread.domains.base import BroadInit, Domain, Mixture, OptionTask, OwnOrigin, StartDistribution, StatePool
from retread.errors import RetreadError, validated
from retread.skills.config import TrainConfig, resolve
from retread.skills.io import exclusive_dir, write_json_atomic
from retread.skills.option import SB3Policy
from retread.skills.residual import ResidualAction, ResidualEnv, ResidualPolicy
from retread.skills.rollout import episodes_set, merge_sets, rollout, without_sources
from retread.skills.samples import SampleSet
from retread.skills.training import (PRACTISED_SEED_OFFSET, TrainingJob, TrainResult, probe_set, result_episodes, result_set_of,
                                     train)
from retread.skills.zoo import ZooEntry, library_versions, locate_entry, named_dir, publish, read_entry, resolve_variant
from retread.stats import rate_with_interval


def option_job(
    domain: Domain,
    option: str,
    *,
    start: StartDistribution | None = None,
    task: OptionTask | None = None,
    warm_start: Path | None = None,
    judged_from: StartDistribution | None = None,
) -> TrainingJob:
    """A training job whose episodes start from ``start`` (default: the option's own origin stager).

    Convergence and the result set are measured from ``judged_from`` (default: the start distribution the
    option is trained from); the probe env samples INIT broadly. Training and convergence use ``task`` and the
    option's ``training_constraint``; the recorded sets (``record``: the result set, ``probe``) run the option
    as a plan does, stopped at its own TERM: a plan ends a result method's Kinova3 grasp as soon as it holds the
    cup, not at the pose it was trained to reach, so sets recorded at that pose told the oracle of ends the plan
    never hands over.
    """
    start = start or OwnOrigin()
    starts = {"train": start, "eval": judged_from or start, "record": judged_from or start, "probe": BroadInit()}

    def make_env(purpose: str):
        judging = purpose in ("train", "eval")
        return domain.make_env(option, start=starts[purpose], task=task if judging else None, training=judging)

    return TrainingJob(option, domain.name, domain.layout, make_env, warm_start)


def independent_job(domain: Domain, option: str, config: TrainConfig, warm_start: Path | None = None) -> TrainingJob:
    """``option`` trained from its own origin, or a ``broad_start_fraction`` of its episodes from its probe stager;
    judged from its origin alone either way, which is where the plan starts it."""
    broad = config.broad_start_fraction
    start = Mixture([(OwnOrigin(), 1.0 - broad), (BroadInit(), broad)]) if broad else None
    return option_job(domain, option, start=start, judged_from=OwnOrigin(), warm_start=warm_start)


def option_config(domain: Domain, option: str, **overrides) -> TrainConfig:
    return resolve(domain.config_path, option, **overrides)


def default_run_dir(domain: Domain, name: str, seed: int) -> Path:
    return RUNS_DIR / domain.name / f"{name}-seed{seed}"


def adaptation_run_dir(domain: Domain, name: str, seed: int) -> Path:
    """The run folder of the adaptation ``name`` (its long name): ``runs/<domain>/<name>-seed<seed>`` if a run made
    before ids is there (committed checkpoints of partial entries resume from it), else named by its short id,
    as its zoo entry is (:func:`~retread.skills.zoo.named_dir`)."""
    return named_dir(RUNS_DIR / domain.name, name, f"-seed{seed}")


@validated(unchecked=("domain",))
def train_independent(
    domain: Domain,
    option: str,
    *,
    steps: int | None = None,
    seed: int | None = None,
    resume: bool = False,
    run_dir: Path | None = None,
    publish_to_zoo: bool = True,
    force: bool = False,
    reuse: Domain | None = None,
    residual: bool = False,
    progress: bool = True,
    log=print,
) -> tuple[TrainResult, ZooEntry | None]:
    """Train ``option`` from its own origin stager (the paper's independent training; see :func:`independent_job`).

    ``reuse``: another domain whose zoo entry of the same option the policy starts from (its
    ``finetune_kwargs`` apply), so a skill trained on one task is carried to another instead of trained anew;
    the two domains' observation and action spaces must match. Its first evaluation, at step 0, is the reused
    policy as it is. ``residual``: the reused policy is kept as it is and acts through the domain's view
    (:meth:`~retread.domains.base.Domain.residual_view`), and a new policy learns only its correction
    (:mod:`retread.skills.residual`), with ``residual_kwargs`` in place of ``finetune_kwargs``. Publishing refuses
    a run that did not converge or measures below the zoo's entry unless ``force``.
    """
    if residual and reuse is None:
        raise RetreadError("a residual corrects a reused policy: name the domain it comes from with --reuse")
    config = option_config(domain, option, total_steps=steps, seed=seed)
    warm_start, parent = None, {}
    if reuse is not None:
        source = read_entry(locate_entry(reuse.zoo_dir, option, None, reuse.name))
        parent = {"reused_from": {"domain": reuse.name, "option": option, "model.zip": source.manifest["files"]["model.zip"]}}
        if not residual:
            warm_start = warm_start_model(source, "reuse it with --residual")
    name = option if reuse is None else f"{option}-{'residual-' if residual else ''}from-{reuse.name}"
    run_dir = run_dir or default_run_dir(domain, name, config.seed)
    job = independent_job(domain, option, config, warm_start)
    if residual:
        parent["residual"] = residual_settings(domain, reuse, option, run_dir)
        job = residual_job(domain, job, parent, reuse, source)
    result = TrainResult.from_run(run_dir) if force else None  # publishing refused a finished run: --force takes it as it is
    if result is None or not (result.converged or result.steps >= config.total_steps):
        result = train(job, config, run_dir, resume=resume, progress=progress, log=log)
    entry = None
    if publish_to_zoo:
        command = f"retread train {option} --domain {domain.name} --seed {config.seed} --steps {config.total_steps}"
        if reuse is not None:
            command += f" --reuse {reuse.name}" + (" --residual" if residual else "")
        entry = publish(run_dir, domain.zoo_dir / option,
                        {"name": option, "kind": "independent", **parent, "command": command}, force=force)
    return result, entry


def warm_start_model(entry: ZooEntry, fix: str) -> Path:
    """The model a warm start continues: ``entry``'s. A residual entry's is only a correction of another policy
    (:mod:`retread.skills.residual`), which continued on its own would act without it: refused, naming ``fix``."""
    if "residual" in entry.manifest:
        raise RetreadError(f"{entry.path} is a residual correction of {entry.manifest['reused_from']['domain']}'s "
                           f"{entry.manifest['reused_from']['option']}, which a warm start cannot continue on its own; {fix}")
    return entry.path / "model.zip"


RESIDUAL_SETTINGS = "residual.json"  # a residual run's view settings, beside its checkpoint


def residual_settings(domain: Domain, reuse: Domain, option: str, run_dir: Path) -> dict:
    """The view's settings a residual run trains with, kept in its run folder: a resume uses the same, and a start
    that training then refuses (a checkpoint is there) leaves them as they were."""
    path = Path(run_dir) / RESIDUAL_SETTINGS
    if path.exists():
        return json.loads(path.read_text())
    settings = domain.residual_view(reuse, option)
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, settings)
    return settings


def residual_job(domain: Domain, job: TrainingJob, manifest: dict, source: Domain, base: ZooEntry) -> TrainingJob:
    """``job`` with its envs acting through ``source``'s zoo entry ``base`` (``manifest``: reused_from, residual)."""
    action = _residual_action(domain, manifest, source, base, None)
    make_env = job.make_env
    return replace(job, make_env=lambda purpose: ResidualEnv(make_env(purpose), action), residual=True)


def _residual_action(domain: Domain, manifest: dict, source: Domain, base: ZooEntry, spaces: tuple | None
                     ) -> ResidualAction:
    reused = manifest["reused_from"]
    if base.manifest["files"]["model.zip"] != reused["model.zip"]:
        raise RetreadError(f"this residual corrects {source.name}'s {reused['option']} as it was when trained, and "
                           f"{base.path} has changed since; train it again with `{manifest.get('command', 'retread train')}`")
    view, scale = domain.make_view(manifest["residual"])
    return ResidualAction(entry_policy(source, base, spaces), view, scale)


def entry_policy(domain: Domain, entry: ZooEntry, spaces: tuple | None = None) -> SB3Policy | ResidualPolicy:
    """The entry's policy, its checkpoint checked against ``spaces`` (observation, action; default: the domain's,
    which builds a simulator); a residual entry's acts through the policy it corrects."""
    spaces = spaces or domain.spaces()
    return deployed_policy(domain, entry, SB3Policy(entry.model(observation_space=spaces[0], action_space=spaces[1])),
                           spaces)


def deployed_policy(domain: Domain, entry: ZooEntry, policy: SB3Policy, spaces: tuple) -> SB3Policy | ResidualPolicy:
    """``policy`` (the entry's trained model) as a plan runs it: a residual entry's acts through the policy it
    corrects, that one loaded from its own zoo and checked against ``spaces`` too."""
    if "residual" not in entry.manifest:
        return policy
    from retread.domains import get_domain

    reused = entry.manifest["reused_from"]
    source = get_domain(reused["domain"])
    base = read_entry(locate_entry(source.zoo_dir, reused["option"], None, source.name))
    return ResidualPolicy(_residual_action(domain, entry.manifest, source, base, spaces), policy)


@validated(unchecked=("domain",))
def practise(domain: Domain, option: str, upstream: str, episodes: int | None = None, *, seed: int | None = None,
             zoo: Path | None = None) -> tuple[ZooEntry, SampleSet]:
    """Roll the zoo's ``option`` out from the zoo's ``upstream``'s recorded ends (the successful states of its result
    set, recorded from its own origin): *practised* episodes, kept in the option's episode set beside its own ones,
    which replace any earlier practised episodes and which only a practised library reads, for the option run after
    that upstream (``Library(practised=True).record(option, after=(upstream, None))``): a prediction from them has
    seen the pair run, so it is no longer a priori. Returns the entry and the episodes.
    """
    if upstream == option:
        raise RetreadError(f"{option} cannot be practised from its own ends: name the option a plan runs before it")
    zoo = zoo or domain.zoo_dir
    path = locate_entry(zoo, option, None, domain.name)
    source = read_entry(locate_entry(zoo, upstream, None, domain.name))
    ends = source.sample_set("result")
    ok = ends.extras["success"].astype(bool)
    if ends.states is None or not ok.any():
        raise RetreadError(f"the zoo's {upstream} has no successful end states to practise {option} from; "
                           f"re-record its result set with `{source.regenerate}`")
    episodes = option_config(domain, option).probe_episodes if episodes is None else episodes
    with exclusive_dir(path, "practised"):
        entry = read_entry(path)  # under the lock: a probe run may have replaced its episodes a moment ago
        seed = entry.manifest["seed"] if seed is None else seed
        policy = entry_policy(domain, entry)
        env = domain.make_env(option, start=StatePool(ends.states[ok]))
        try:
            runs = rollout(env, policy, episodes, seed=seed + PRACTISED_SEED_OFFSET)
        finally:
            env.close()
        practised = episodes_set(runs, source="practised", option=option, domain=domain.name, layout=domain.layout, seed=seed)
        kept = without_sources(entry.sample_set("episodes"), "practised")
        command = f"retread probe {option} --domain {domain.name} --practised-from {upstream} --episodes {episodes} --seed {seed}"
        entry.replace_set("episodes", merge_sets([kept, practised]), practised={
            "command": command, "upstream": upstream, "upstream_result.npz": source.manifest["files"]["result.npz"],
            "episodes": episodes, "seed": seed, "success": rate_with_interval(practised.extras["success"]),
            "versions": library_versions()})
    return entry, practised


@validated(unchecked=("domain",))
def reprobe(domain: Domain, option: str, episodes: int | None = None, *, variant: str | None = None,
            seed: int | None = None, zoo: Path | None = None, result_set: bool = False) -> tuple[ZooEntry, SampleSet]:
    """Re-roll a zoo option's probe episodes from the domain's current probe stager; the policy is unchanged.

    The probes only feed the competence model, so a broader probe stager needs
    rollouts, not retraining. The result episodes are kept; the manifest says
    which command made the new probes. ``variant`` names an adapted entry of
    ``option``, by its long name or its id. ``result_set`` re-rolls the result set too, from the starts the entry
    was trained from, with the option run as a plan runs it (an entry made before the recorded sets stopped at TERM
    records where the plan really leaves it). Returns the entry and the new probe episodes.
    """
    zoo = zoo or domain.zoo_dir
    variant = resolve_variant(zoo, variant, domain.name) if variant else None  # an id: the long name it stands for
    path = locate_entry(zoo, option, variant, domain.name)
    entry = read_entry(path)
    if entry.option != option:
        raise RetreadError(f"{variant!r} is an adaptation of {entry.option}, not of {option}")
    m = entry.manifest
    if result_set and not (m.get("kind") == "adapted" and m["pair"][0] == option):
        raise RetreadError(f"{variant or option} was trained on its own TERM, so its result set already stops there; "
                           "--result-set re-records a result method's entry (one that retrained the upstream)")
    seed = m["seed"] if seed is None else seed
    config = option_config(domain, option)
    episodes = config.probe_episodes if episodes is None else episodes
    with exclusive_dir(path, "re-probed"):
        entry = read_entry(path)  # again under the lock: a practise run may have replaced its episodes since
        policy = entry_policy(domain, entry)
        job = option_job(domain, option, start=StatePool(entry.sample_set("origin").states) if result_set else None)
        probes = probe_set(job, policy, episodes, seed)
        parts = [without_sources(entry.sample_set("episodes"), "probe", *(["result"] if result_set else [])), probes]
        command = f"retread probe {option} --domain {domain.name} --episodes {episodes} --seed {seed}" + \
            (f" --variant {variant}" if variant else "")
        if result_set:
            results = result_episodes(job, policy, config.result_episodes, seed)
            entry.replace_set("result", result_set_of(job, results, seed),
                              success_own_origin=rate_with_interval([e.success for e in results]),
                              result_set={"command": command + " --result-set", "episodes": len(results), "seed": seed})
            parts.append(episodes_set(results, source="result", option=option, domain=domain.name,
                                      layout=domain.layout, seed=seed))
            command += " --result-set"
        entry.replace_set("episodes", merge_sets(parts),
                          probes={"command": command, "episodes": episodes, "seed": seed, "versions": library_versions()})
    return entry, probes
