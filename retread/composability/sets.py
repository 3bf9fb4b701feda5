"""The record of an option the oracle reasons about: its origin and result sets and its episodes.

- origin: start states the option was actually trained from (O_j);
- result: states where rollouts of the option actually ended, from starts drawn
  from its own origin set (R_i), each with a success flag.

Each is a :class:`~retread.skills.samples.SampleSet` of its own kind.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from retread.errors import RetreadError
from retread.skills.option import OptionSpec
from retread.skills.rollout import SOURCE_CODES
from retread.skills.samples import SampleSet


@dataclass
class OptionRecord:
    """Everything the oracle knows about one option; no simulator, no policy."""

    name: str
    spec: OptionSpec
    origin: SampleSet
    result: SampleSet
    episodes: SampleSet  # start features -> success, end features (result rollouts + probes)

    @property
    def layout(self):
        return self.result.layout

    @property
    def practised(self) -> bool:
        """Whether its episodes hold some practised from an upstream's ends: a prediction from it is not a priori."""
        return bool(np.any(self.episodes.extras["source"] == SOURCE_CODES["practised"]))

    def own_success(self) -> float:
        return float(np.mean(self.result.extras["success"]))

    def successful_ends(self) -> SampleSet:
        return self.result.subset(self.result.extras["success"].astype(bool))


def mode_of(records: list[OptionRecord]) -> str:
    """How a prediction from ``records`` is labelled in every output: ``practised`` when one holds practised episodes."""
    return "practised" if any(record.practised for record in records) else "a priori"


class NothingPractised(RetreadError):
    """A practised prediction of a plan none of whose options holds practised episodes from the option before it."""

    def __init__(self):
        super().__init__("no option of the plan was practised after the one before it; practise one with "
                         "`retread probe OPTION --practised-from UPSTREAM` (the option a plan runs before OPTION)")
