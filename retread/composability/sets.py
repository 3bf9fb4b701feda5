"""Origin and result sets, and the record of an option the oracle reasons about.

- ``OriginSet``: start states an option was actually trained from (O_j).
- ``ResultSet``: states where rollouts of the option actually ended, from
  starts drawn from its own origin set (R_i), each with a success flag.

Both are :class:`~retread.skills.samples.SampleSet` files with a fixed kind.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from retread.skills.option import OptionSpec
from retread.skills.samples import SampleSet


class _Role:
    kind: str

    @classmethod
    def load(cls, path, regenerate: str = "") -> SampleSet:
        return SampleSet.load(path, kind=cls.kind, regenerate=regenerate)


class OriginSet(_Role):
    kind = "origin"


class ResultSet(_Role):
    kind = "result"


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
