"""SampleSet files (retread.skills.samples), feature layouts/views, and wilson_interval."""

from __future__ import annotations

import json
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest

from retread.errors import RetreadError
from retread.skills import samples as samples_module
from retread.skills.features import FeatureLayout, FeatureView
from retread.skills.samples import FORMAT_VERSION, SampleSet
from retread.stats import rate_with_interval, wilson_interval

LAYOUT = FeatureLayout.of([("ee_pos", 3), ("ee_quat", 4), ("gripper", 1), ("x", 1)])
REGEN = "retread train reach --domain kinova3"


def make_set(kind="episodes", n=200, seed=0, states=True):
    rng = np.random.default_rng(seed)
    feats = rng.normal(size=(n, LAYOUT.size))
    extras = {
        "success": rng.random(n) < 0.6,
        "end_features": rng.normal(size=(n, LAYOUT.size)),
        "steps": rng.integers(1, 200, n).astype(np.int32),
        "source": np.full(n, 3, dtype=np.int8),
    }
    return SampleSet(kind, "reach", "kinova3", LAYOUT, feats, rng.normal(size=(n, 11)) if states else None, extras,
                     seed=seed, meta={"note": "test"})


def read_header(path):
    with np.load(path, allow_pickle=False) as data:
        return json.loads(str(data["header"]))


def assert_same(a: SampleSet, b: SampleSet):
    assert (a.kind, a.option, a.domain, a.layout, a.seed, a.meta) == (b.kind, b.option, b.domain, b.layout, b.seed, b.meta)
    np.testing.assert_array_equal(a.features, b.features)
    if a.states is None:
        assert b.states is None
    else:
        np.testing.assert_array_equal(a.states, b.states)
    assert set(a.extras) == set(b.extras)
    for k in a.extras:
        np.testing.assert_array_equal(a.extras[k], b.extras[k])
        assert a.extras[k].dtype == b.extras[k].dtype


# --- round trip ------------------------------------------------------------------------------


@pytest.mark.parametrize("states", [True, False])
def test_round_trip(tmp_path, states):
    s = make_set(states=states)
    path = s.save(tmp_path / "sub" / "episodes.npz")  # parent created
    assert path == tmp_path / "sub" / "episodes.npz" and path.exists()
    loaded = SampleSet.load(path, kind="episodes")
    assert_same(s, loaded)
    assert loaded.content_hash() == s.content_hash()


def test_header_fields(tmp_path):
    s = make_set(seed=7)
    s.save(tmp_path / "s.npz")
    h = read_header(tmp_path / "s.npz")
    assert h["format"] == FORMAT_VERSION
    assert h["kind"] == "episodes" and h["option"] == "reach" and h["domain"] == "kinova3"
    assert h["feature_names"] == ["ee_pos.0", "ee_pos.1", "ee_pos.2", "ee_quat.0", "ee_quat.1", "ee_quat.2", "ee_quat.3", "gripper", "x"]
    assert FeatureLayout.from_json(h["layout"]) == LAYOUT
    assert h["count"] == 200 and h["seed"] == 7
    assert h["hash"] == s.content_hash() and len(h["hash"]) == 64
    assert h["meta"] == {"note": "test"}
    assert h == s.header()


def test_hash_depends_on_content():
    a, b = make_set(seed=1), make_set(seed=1)
    assert a.content_hash() == b.content_hash()
    b.features[0, 0] += 1e-9
    assert a.content_hash() != b.content_hash()
    c = make_set(seed=1)
    c.extras["steps"][3] += 1
    assert a.content_hash() != c.content_hash()


def test_subset_keeps_everything():
    s = make_set()
    mask = s.extras["success"]
    sub = s.subset(mask)
    assert len(sub) == int(mask.sum())
    np.testing.assert_array_equal(sub.features, s.features[mask])
    np.testing.assert_array_equal(sub.states, s.states[mask])
    np.testing.assert_array_equal(sub.extras["end_features"], s.extras["end_features"][mask])
    assert sub.kind == s.kind and sub.layout == s.layout


def test_extra_with_wrong_length_is_rejected():
    with pytest.raises(ValueError, match="extra 'success' has 3 rows"):
        SampleSet("origin", "o", "d", LAYOUT, np.zeros((4, LAYOUT.size)), None, {"success": np.ones(3, bool)})


# --- load errors ---------------------------------------------------------------------------------


def test_wrong_kind(tmp_path):
    make_set(kind="origin").save(tmp_path / "o.npz")
    with pytest.raises(RetreadError, match=r"holds a origin set, expected a result set") as info:
        SampleSet.load(tmp_path / "o.npz", kind="result", regenerate=REGEN)
    assert str(tmp_path / "o.npz") in str(info.value) and REGEN in str(info.value)
    assert SampleSet.load(tmp_path / "o.npz").kind == "origin"  # no kind: anything goes


def test_missing_file(tmp_path):
    with pytest.raises(RetreadError, match="does not exist") as info:
        SampleSet.load(tmp_path / "nope.npz", regenerate=REGEN)
    assert REGEN in str(info.value)


def _corruptions(raw: bytes) -> dict[str, bytes]:
    return {
        "truncated-half": raw[: len(raw) // 2],
        "truncated-tail": raw[:-10],
        "truncated-head": raw[:40],
        "empty": b"",
        "garbage": bytes(np.random.default_rng(0).integers(0, 256, 2000, dtype=np.uint8)),
        "text": b"this is not a sample set\n" * 20,
    }


@pytest.mark.parametrize("case", list(_corruptions(b"x" * 100)))
def test_corrupt_file_names_file_and_fix(tmp_path, case):
    path = tmp_path / "result.npz"
    make_set(kind="result").save(path)
    path.write_bytes(_corruptions(path.read_bytes())[case])
    with pytest.raises(RetreadError) as info:
        SampleSet.load(path, kind="result", regenerate=REGEN)
    message = str(info.value)
    assert str(path) in message and "corrupt" in message
    assert f"regenerate it with `{REGEN}`" in message


def _member_data_offset(raw: bytes, path: Path, member: str) -> int:
    with zipfile.ZipFile(path) as z:
        info = z.getinfo(member)
    name_len, extra_len = struct.unpack("<HH", raw[info.header_offset + 26 : info.header_offset + 30])
    return info.header_offset + 30 + name_len + extra_len


def test_bad_crc_is_corrupt(tmp_path):
    """Member data that does not match its recorded CRC-32 (here: the central directory's CRC is altered)."""
    path = tmp_path / "result.npz"
    make_set(kind="result").save(path)
    raw = bytearray(path.read_bytes())
    entry = raw.index(b"PK\x01\x02")  # first central-directory entry
    while raw[entry + 46 : entry + 46 + len(b"features.npy")] != b"features.npy":
        entry = raw.index(b"PK\x01\x02", entry + 4)
    raw[entry + 16 : entry + 20] = bytes(b ^ 0xFF for b in raw[entry + 16 : entry + 20])
    path.write_bytes(bytes(raw))
    with pytest.raises(RetreadError, match="corrupt") as info:
        SampleSet.load(path, regenerate=REGEN)
    assert str(path) in str(info.value) and REGEN in str(info.value)


@pytest.mark.parametrize("member", ["header.npy", "features.npy"])
def test_damaged_deflate_stream_is_corrupt(tmp_path, member):
    path = tmp_path / "result.npz"
    make_set(kind="result").save(path)
    raw = bytearray(path.read_bytes())
    start = _member_data_offset(bytes(raw), path, member)
    raw[start : start + 8] = b"\xff" * 8  # invalid deflate block type
    path.write_bytes(bytes(raw))
    with pytest.raises(RetreadError, match="corrupt") as info:
        SampleSet.load(path, regenerate=REGEN)
    assert str(path) in str(info.value) and REGEN in str(info.value)


def test_tampered_content_fails_hash_check(tmp_path):
    path = tmp_path / "origin.npz"
    s = make_set(kind="origin")
    s.save(path)
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    arrays["features"] = arrays["features"].copy()
    arrays["features"][5, 2] += 0.25
    with open(path, "wb") as f:
        np.savez_compressed(f, **arrays)  # header (and its hash) unchanged
    assert read_header(path)["hash"] == s.content_hash()
    with pytest.raises(RetreadError, match="does not match the hash") as info:
        SampleSet.load(path, kind="origin", regenerate=REGEN)
    assert str(path) in str(info.value) and REGEN in str(info.value)


def test_wrong_format_version(tmp_path):
    path = tmp_path / "origin.npz"
    s = make_set(kind="origin")
    header = s.header()
    header["format"] = FORMAT_VERSION + 1
    with open(path, "wb") as f:
        np.savez_compressed(f, header=np.array(json.dumps(header)), **s._arrays())
    with pytest.raises(RetreadError, match="has format"):
        SampleSet.load(path)


# --- atomic writes -----------------------------------------------------------------------------------


def test_failed_write_keeps_previous_file_and_leaves_no_temp(tmp_path, monkeypatch):
    path = tmp_path / "episodes.npz"
    old = make_set(seed=1)
    old.save(path)
    before = path.read_bytes()

    def broken(file, *args, **kwargs):
        file.write(b"PK\x03\x04 half a zip")  # fail midway, after writing something
        raise OSError("disk full")

    monkeypatch.setattr(samples_module.np, "savez_compressed", broken)
    with pytest.raises(OSError, match="disk full"):
        make_set(seed=2).save(path)
    monkeypatch.undo()

    assert path.read_bytes() == before
    assert_same(old, SampleSet.load(path))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episodes.npz"]


def test_failed_first_write_leaves_nothing(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(samples_module.np, "savez_compressed", broken)
    with pytest.raises(RuntimeError):
        make_set().save(tmp_path / "new.npz")
    assert list(tmp_path.iterdir()) == []


def test_overwrite_replaces(tmp_path):
    path = tmp_path / "s.npz"
    make_set(seed=1).save(path)
    new = make_set(seed=2)
    new.save(path)
    assert_same(new, SampleSet.load(path))
    assert [p.name for p in tmp_path.iterdir()] == ["s.npz"]


# --- FeatureLayout / FeatureView -----------------------------------------------------------------------


def test_layout_basics():
    assert LAYOUT.size == 9
    assert LAYOUT.field_names == ("ee_pos", "ee_quat", "gripper", "x")
    assert LAYOUT.column_names[:4] == ("ee_pos.0", "ee_pos.1", "ee_pos.2", "ee_quat.0")
    assert LAYOUT.column_names[-2:] == ("gripper", "x")
    assert LAYOUT.slice("ee_quat") == slice(3, 7) and LAYOUT.slice("x") == slice(8, 9)
    with pytest.raises(KeyError, match="not in this layout"):
        LAYOUT.slice("nope")
    assert FeatureLayout.from_json(LAYOUT.to_json()) == LAYOUT
    assert FeatureLayout.from_json(json.loads(json.dumps(LAYOUT.to_json()))) == LAYOUT


def test_pack():
    v = LAYOUT.pack(ee_pos=[1, 2, 3], ee_quat=(1, 0, 0, 0), gripper=0.5, x=np.array([7.0]))
    np.testing.assert_array_equal(v, [1, 2, 3, 1, 0, 0, 0, 0.5, 7])
    assert v.dtype == np.float64
    with pytest.raises(KeyError, match="missing features"):
        LAYOUT.pack(ee_pos=[1, 2, 3], ee_quat=(1, 0, 0, 0), gripper=0.5)
    with pytest.raises(ValueError):
        LAYOUT.pack(ee_pos=[1, 2], ee_quat=(1, 0, 0, 0), gripper=0.5, x=1)


def test_view_single_vector_and_batch():
    v = LAYOUT.pack(ee_pos=[1, 2, 3], ee_quat=(1, 0, 0, 0), gripper=0.8, x=-1)
    single = LAYOUT.view(v)
    assert isinstance(single, FeatureView) and len(single) == 1
    np.testing.assert_array_equal(single["ee_pos"], [1, 2, 3])
    assert np.ndim(single["gripper"]) == 0 and single["gripper"] == pytest.approx(0.8)
    assert bool(single["gripper"] > 0.5) is True  # a plain bool for one state

    batch = LAYOUT.view(np.stack([v, v * 2, v * 3]))
    assert len(batch) == 3
    assert batch["ee_pos"].shape == (3, 3) and batch["ee_quat"].shape == (3, 4)
    assert batch["gripper"].shape == (3,)  # size-1 fields lose their last axis
    np.testing.assert_array_equal(batch["x"], [-1, -2, -3])
    np.testing.assert_array_equal(batch["gripper"] > 1.0, [False, True, True])

    with pytest.raises(ValueError, match="layout expects 9"):
        LAYOUT.view(np.zeros((2, 8)))
    with pytest.raises(KeyError):
        batch["nope"]


def test_sample_set_view_and_reshape():
    flat = np.arange(2 * LAYOUT.size, dtype=float)
    s = SampleSet("origin", "o", "d", LAYOUT, flat)  # flat input is reshaped to (N, F)
    assert s.features.shape == (2, LAYOUT.size) and len(s) == 2
    np.testing.assert_array_equal(s.view()["x"], [8.0, 17.0])


# --- wilson_interval ---------------------------------------------------------------------------------


def test_wilson_interval():
    lo, hi = wilson_interval(0, 10)
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(0.2775, abs=1e-3)
    lo, hi = wilson_interval(10, 10)
    assert hi == pytest.approx(1.0, abs=1e-12) and lo == pytest.approx(0.7225, abs=1e-3)
    lo, hi = wilson_interval(5, 10)
    assert lo < 0.5 < hi and lo == pytest.approx(1 - hi)  # symmetric about 0.5
    assert lo == pytest.approx(0.2366, abs=1e-3) and hi == pytest.approx(0.7634, abs=1e-3)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    for s, n in [(1, 3), (37, 100), (999, 1000), (3, 7)]:
        lo, hi = wilson_interval(s, n)
        assert 0.0 <= lo <= s / n <= hi <= 1.0
    narrow = wilson_interval(500, 1000)
    assert narrow[1] - narrow[0] < wilson_interval(5, 10)[1] - wilson_interval(5, 10)[0]


def test_rate_with_interval():
    r = rate_with_interval([True, False, True, True])
    assert r["rate"] == 0.75 and r["n"] == 4 and r["low"] < 0.75 < r["high"]
    assert rate_with_interval([]) == {"rate": 0.0, "low": 0.0, "high": 1.0, "n": 0}


def test_wilson_interval_contains_observed_rate_at_the_extremes():
    for n in range(1, 101):
        assert wilson_interval(0, n)[0] == 0.0, n
        assert wilson_interval(n, n)[1] == 1.0, n
