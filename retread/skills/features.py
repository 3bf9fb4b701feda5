"""Named feature vectors: the one description of a state that every layer shares.

A domain declares a :class:`FeatureLayout` (ordered named fields with sizes). A
state's features are a flat float vector in that layout; a batch is an
``(N, F)`` array. :class:`FeatureView` gives named access to either, so one
predicate (``INIT``, ``TERM``, ...) works on a single state inside the env loop
and on 100 000 recorded samples inside the oracle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np

# Fields every domain provides, because the paper's pose distance and the
# set plots are defined on them.
EE_POS = "ee_pos"
EE_QUAT = "ee_quat"  # (w, x, y, z), unit norm


@dataclass(frozen=True)
class FeatureLayout:
    fields: tuple[tuple[str, int], ...]

    @classmethod
    def of(cls, fields: Iterable[tuple[str, int]]) -> "FeatureLayout":
        return cls(tuple((str(name), int(size)) for name, size in fields))

    @property
    def size(self) -> int:
        return sum(size for _, size in self.fields)

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.fields)

    @property
    def column_names(self) -> tuple[str, ...]:
        """One name per column: ``ee_pos.0``, ``ee_pos.1``, ..., ``context``."""
        names = []
        for name, size in self.fields:
            names.extend([name] if size == 1 else [f"{name}.{i}" for i in range(size)])
        return tuple(names)

    def slice(self, name: str) -> slice:
        start = 0
        for field, size in self.fields:
            if field == name:
                return slice(start, start + size)
            start += size
        raise KeyError(f"feature {name!r} is not in this layout; it has {', '.join(self.field_names)}")

    def view(self, array: np.ndarray) -> "FeatureView":
        return FeatureView(self, np.asarray(array, dtype=np.float64))

    def pack(self, **values) -> np.ndarray:
        """Build one feature vector from named values (every field required)."""
        missing = set(self.field_names) - set(values)
        if missing:
            raise KeyError(f"missing features: {sorted(missing)}")
        out = np.empty(self.size, dtype=np.float64)
        for name, _ in self.fields:
            out[self.slice(name)] = np.asarray(values[name], dtype=np.float64).ravel()
        return out

    def to_json(self) -> list[list]:
        return [[name, size] for name, size in self.fields]

    @classmethod
    def from_json(cls, data) -> "FeatureLayout":
        return cls.of((name, size) for name, size in data)


class FeatureView:
    """Named columns of one feature vector ``(F,)`` or of a batch ``(N, F)``.

    Fields of size 1 come back without their last axis, so ``f["gripper"] > 0.5``
    is a bool for one state and a bool array for a batch.
    """

    __slots__ = ("layout", "array")

    def __init__(self, layout: FeatureLayout, array: np.ndarray):
        if array.shape[-1] != layout.size:
            raise ValueError(f"feature array has {array.shape[-1]} columns, layout expects {layout.size}")
        self.layout = layout
        self.array = array

    def __getitem__(self, name: str) -> np.ndarray:
        part = self.array[..., self.layout.slice(name)]
        return part[..., 0] if part.shape[-1] == 1 else part

    def __len__(self) -> int:
        return 1 if self.array.ndim == 1 else self.array.shape[0]
