"""The skill library a plan draws on: zoo entries of a domain, as records and policies."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from retread.composability.oracle import Oracle
from retread.composability.sets import OptionRecord
from retread.defaults import DEFAULT_ESTIMATOR, DEFAULT_THRESHOLD
from retread.domains import get_domain
from retread.domains.base import Domain, OptionEnv
from retread.domains.training import deployed_policy, entry_policy
from retread.errors import RetreadError
from retread.skills.checkpoint import check_spaces
from retread.skills.option import Option, SB3Policy
from retread.skills.rollout import without_sources
from retread.skills.zoo import ZooEntry, entry_dir, list_entries, locate_entry, read_entry, resolve_variant


@dataclass
class Library:
    """A domain's zoo: ``root`` defaults to the shipped ``retread/zoo/<domain>``.

    ``practised``: a record of the zoo's own option run after the zoo's own upstream it was practised from
    (:func:`~retread.domains.training.practise`) keeps those practised episodes, so predictions from it have seen
    that pair run; by default they are left out and every prediction is a priori.
    """

    domain: Domain
    zoo: Path | None = None
    practised: bool = False
    # entries already verified, with the stat of their files then: hashing ~5 MB per lookup adds up
    _verified: dict[Path, tuple[tuple, ZooEntry]] = field(default_factory=dict, init=False, repr=False, compare=False)

    @classmethod
    def of(cls, domain: str | Domain, zoo: Path | None = None, *, practised: bool = False) -> "Library":
        return cls(get_domain(domain) if isinstance(domain, str) else domain, zoo, practised)

    @property
    def root(self) -> Path:
        return Path(self.zoo) if self.zoo is not None else self.domain.zoo_dir

    def variant_name(self, variant: str | None) -> str | None:
        """The long name of an adapted entry a user may name by its id (:func:`~retread.skills.zoo.resolve_variant`)."""
        return resolve_variant(self.root, variant, self.domain.name) if variant else None

    def entry_path(self, option: str, variant: str | None = None) -> Path:
        return entry_dir(self.root, option, self.variant_name(variant))

    def has(self, option: str, variant: str | None = None) -> bool:
        try:
            return (self.entry_path(option, variant) / "manifest.json").exists()
        except RetreadError:  # an id no entry has
            return False

    def entry(self, option: str, variant: str | None = None) -> ZooEntry:
        if option not in self.domain.option_names:
            raise RetreadError(
                f"the plan needs option {option!r}, which domain {self.domain.name!r} does not define; "
                f"it defines {', '.join(self.domain.option_names)}"
            )
        path = locate_entry(self.root, option, self.variant_name(variant), self.domain.name)
        known = self._verified.get(path)
        if known is None or known[0] != _signature(path, known[1]):
            entry = read_entry(path)
            known = self._verified[path] = (_signature(path, entry), entry)
        return known[1]

    def record(self, option: str, variant: str | None = None, *, after: tuple[str, str | None] | None = None
               ) -> OptionRecord:
        """``after``: the option and variant a plan runs before this one, for a practised library."""
        entry = self.entry(option, variant)
        episodes = entry.sample_set("episodes")
        if not self._practised_after(entry, variant, after):
            episodes = without_sources(episodes, "practised")
        return OptionRecord(option, self.domain.spec(option), entry.sample_set("origin"), entry.sample_set("result"), episodes)

    def records(self, options: list[str], variants: dict[str, str | None]) -> list[OptionRecord]:
        """The records of ``options`` run in that order, each after the one before (which a practised library asks)."""
        return [self.record(option, variant, after=after) for option, variant, after in chain_steps(options, variants)]

    def _practised_after(self, entry: ZooEntry, variant: str | None, after: tuple[str, str | None] | None) -> bool:
        """Whether ``entry``'s practised episodes apply: a practised library, the zoo's own option after the zoo's own
        upstream it was practised from, whose result set is still the one practised from."""
        practised = entry.manifest.get("practised")
        if not (self.practised and practised and variant is None and after == (practised["upstream"], None)):
            return False
        if self.entry(practised["upstream"]).manifest["files"]["result.npz"] != practised["upstream_result.npz"]:
            raise RetreadError(f"{entry.path}'s practised episodes were run from another result set of "
                               f"{practised['upstream']} than the zoo's; practise again with `{practised['command']}`")
        return True

    def option(self, option: str, variant: str | None = None) -> Option:
        entry = self.entry(option, variant)
        policy = entry_policy(self.domain, entry, self._spaces)
        return Option(self.domain.spec(option), policy, policy.model.observation_space, policy.model.action_space,
                      entry.manifest)

    @cached_property
    def _spaces(self):
        return self.domain.spaces()

    def oracle(self, *, estimator: str = DEFAULT_ESTIMATOR, threshold: float = DEFAULT_THRESHOLD, seed: int = 0) -> Oracle:
        """The composability oracle in this domain's comparison space."""
        return Oracle(self.domain.oracle_embedding, pose=self.domain.start_pose, estimator=estimator,
                      threshold=threshold, seed=seed)

    def entries(self) -> list[ZooEntry]:
        return list_entries(self.root)


@dataclass(kw_only=True)
class ZooOption(Option):
    """A trained option from the zoo (:func:`load_option`): its spec, policy and manifest, no simulator yet."""

    domain: Domain
    entry: ZooEntry

    def make_env(self, **kwargs) -> OptionEnv:
        """The option's Gymnasium env, which builds the simulator: started from the option's own origin unless
        ``start=`` says otherwise (the keywords of :class:`~retread.domains.base.OptionEnv`). Refused if its
        spaces are not the policy's."""
        env = self.domain.make_env(self.name, **kwargs)
        try:
            check_spaces(self.entry.path / "model.zip", self.policy.model, env.observation_space, env.action_space,
                         self.entry.regenerate)
        except RetreadError:
            env.close()
            raise
        return env


def load_option(domain: str, option: str, variant: str | None = None) -> ZooOption:
    """``option`` of ``domain`` as the zoo holds it, or its adapted entry ``variant`` (its long name or its id).

    Every file of the entry is checked against the SHA-256 its manifest records. Nothing is simulated: the policy
    keeps the spaces it was trained with, and :meth:`ZooOption.make_env` builds the env when one is wanted.
    """
    library = Library.of(domain)
    entry = library.entry(option, variant)
    if entry.option != option:
        raise RetreadError(f"{variant!r} is an adaptation of {entry.option}, not of {option}")
    model = entry.model()
    spaces = (model.observation_space, model.action_space)
    return ZooOption(library.domain.spec(option), deployed_policy(library.domain, entry, SB3Policy(model), spaces),
                     *spaces, entry.manifest, domain=library.domain, entry=entry)


def _signature(path: Path, entry: ZooEntry) -> tuple:
    """What changes when any file of the entry is rewritten: ``os.replace`` gives a new inode and ctime."""
    stats = []
    for name in ("manifest.json", *entry.manifest["files"]):
        try:
            st = (path / name).stat()
        except FileNotFoundError:
            return ()
        stats.append((name, st.st_ino, st.st_ctime_ns, st.st_mtime_ns, st.st_size))
    return tuple(stats)


def chain_steps(options: list[str], variants: dict[str, str | None]) -> list[tuple[str, str | None, tuple | None]]:
    """(option, variant, the option and variant run before it) for ``options`` run in that order."""
    return [(option, variants.get(option), (options[i - 1], variants.get(options[i - 1])) if i else None)
            for i, option in enumerate(options)]
