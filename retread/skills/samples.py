"""Recorded samples of an option: where it started, where it ended, how it went.

A :class:`SampleSet` holds, per sample, the comparison features (in the
domain's :class:`FeatureLayout`), optionally the full simulator state needed to
restore it exactly, and named per-sample extras (``success``,
``end_features``, ...). It is saved as a compressed ``.npz`` with a JSON
header (kind, option, domain, layout, count, seed, content hash); writes are
atomic and loads verify the hash.

The composability layer gives these sets their roles (origin set, result set);
training records them, which is why the container lives here.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from retread.errors import RetreadError
from retread.skills.features import FeatureLayout, FeatureView
from retread.skills.io import write_npz_atomic

FORMAT_VERSION = 1


@dataclass
class SampleSet:
    kind: str  # "origin", "result" or "episodes"
    option: str
    domain: str
    layout: FeatureLayout
    features: np.ndarray  # (N, F)
    states: np.ndarray | None = None  # (N, S): full simulator states
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # per-sample arrays, first axis N
    seed: int | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.features = np.asarray(self.features, dtype=np.float64).reshape(-1, self.layout.size)
        n = len(self.features)
        if self.states is not None:
            self.states = np.asarray(self.states, dtype=np.float64)
            if self.states.ndim != 2:  # a flat or single state; an empty (0, S) subset keeps its shape
                self.states = self.states.reshape(n, -1)
        for name, value in self.extras.items():
            if len(value) != n:
                raise ValueError(f"extra {name!r} has {len(value)} rows, features have {n}")

    def __len__(self) -> int:
        return len(self.features)

    def view(self) -> FeatureView:
        return self.layout.view(self.features)

    def subset(self, index) -> "SampleSet":
        return SampleSet(
            self.kind,
            self.option,
            self.domain,
            self.layout,
            self.features[index],
            None if self.states is None else self.states[index],
            {k: v[index] for k, v in self.extras.items()},
            self.seed,
            dict(self.meta),
        )

    def content_hash(self) -> str:
        digest = hashlib.sha256()
        for name, array in sorted(self._arrays().items()):
            digest.update(name.encode())
            digest.update(np.ascontiguousarray(array).tobytes())
        return digest.hexdigest()

    def _arrays(self) -> dict[str, np.ndarray]:
        arrays = {"features": self.features}
        if self.states is not None:
            arrays["states"] = self.states
        arrays.update({f"extra.{k}": np.asarray(v) for k, v in self.extras.items()})
        return arrays

    def header(self) -> dict:
        return {
            "format": FORMAT_VERSION,
            "kind": self.kind,
            "option": self.option,
            "domain": self.domain,
            "layout": self.layout.to_json(),
            "feature_names": list(self.layout.column_names),
            "count": len(self),
            "seed": self.seed,
            "hash": self.content_hash(),
            "meta": self.meta,
        }

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        write_npz_atomic(path, header=np.array(json.dumps(self.header())), **self._arrays())
        return path

    @classmethod
    def load(cls, path: str | Path, kind: str | None = None, regenerate: str = "") -> "SampleSet":
        """Load and verify a set; ``regenerate`` is the command named in errors."""
        path = Path(path)
        fix = f"; regenerate it with `{regenerate}`" if regenerate else ""
        if not path.exists():
            raise RetreadError(f"sample set {path} does not exist{fix}")
        try:
            with np.load(path, allow_pickle=False) as data:
                header = json.loads(str(data["header"]))
                arrays = {name: data[name] for name in data.files if name != "header"}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, zlib.error, json.JSONDecodeError, EOFError) as exc:
            raise RetreadError(f"sample set {path} is corrupt ({exc.__class__.__name__}: {exc}){fix}") from None
        if header.get("format") != FORMAT_VERSION:
            raise RetreadError(f"sample set {path} has format {header.get('format')}, expected {FORMAT_VERSION}{fix}")
        if kind is not None and header["kind"] != kind:
            raise RetreadError(f"{path} holds a {header['kind']} set, expected a {kind} set{fix}")
        loaded = cls(
            header["kind"],
            header["option"],
            header["domain"],
            FeatureLayout.from_json(header["layout"]),
            arrays["features"],
            arrays.get("states"),
            {name[len("extra."):]: value for name, value in arrays.items() if name.startswith("extra.")},
            header.get("seed"),
            header.get("meta", {}),
        )
        if loaded.content_hash() != header["hash"]:
            raise RetreadError(f"sample set {path} does not match the hash in its header (corrupt){fix}")
        return loaded
