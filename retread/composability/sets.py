"""The record of an option the oracle reasons about: its origin and result sets and its episodes.

- origin: start states the option was actually trained from (O_j);
- result: states where rollouts of the option actually ended, from starts drawn
  from its own origin set (R_i), each with a success flag.

Each is a :class:`~retread.skills.samples.SampleSet` of its own kind.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from retread.skills.option import OptionSpec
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

    def own_success(self) -> float:
        return float(np.mean(self.result.extras["success"]))

    def successful_ends(self) -> SampleSet:
        return self.result.subset(self.result.extras["success"].astype(bool))
