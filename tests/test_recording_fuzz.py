"""Corrupted recordings: a KitError naming the file, or a valid Recording; never another exception or a hang."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from ref.errors import KitError
from ref.recording import FORMAT_ID, REQUIRED_COLUMNS, read_recording, write_recording
from tests.fuzz_support import SECONDS_PER_READ, byte_mutation as mutation, mutate, time_limit


def _frame(n: int = 120) -> pd.DataFrame:
    rng = np.random.default_rng(3)
    t = np.arange(n) / 512.0
    cols = {c: rng.normal(100, 10, n) for c in REQUIRED_COLUMNS}
    cols.update(t_s=t, enabled=np.ones(n, dtype=int), note_code=rng.integers(0, 9, n))
    return pd.DataFrame(cols)


SIDECAR = {"format": FORMAT_ID, "sample_rate_hz": 512, "pump": {"rate_bpm": 50}, "notes": "fuzz"}


@pytest.fixture(scope="module")
def originals(tmp_path_factory) -> dict[str, bytes]:
    d = tmp_path_factory.mktemp("orig")
    out = {}
    for suffix in (".csv", ".parquet", ".tdms"):
        write_recording(_frame(), SIDECAR, d / f"r{suffix}")
        out[suffix] = (d / f"r{suffix}").read_bytes()
    out[".json"] = (d / "r.json").read_bytes()
    return out


def check_read(path: Path) -> None:
    with time_limit(SECONDS_PER_READ):
        try:
            rec = read_recording(path)
        except KitError as exc:
            assert path.name in str(exc) or path.with_suffix(".json").name in str(exc)
            return
    # Whatever survived corruption must still satisfy the spec.
    for c in REQUIRED_COLUMNS:
        assert c in rec.data.columns
        assert np.isfinite(rec.data[c].to_numpy(dtype=float)).all()
    assert (np.diff(rec.data["t_s"].to_numpy()) > 0).all()
    assert set(np.unique(rec.data["enabled"])) <= {0, 1}
    rate = rec.sidecar["sample_rate_hz"]
    assert rec.sidecar["format"] == FORMAT_ID and math.isfinite(rate) and rate > 0


FUZZ = settings(max_examples=400, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".tdms"])
@FUZZ
@given(muts=st.lists(mutation, min_size=1, max_size=4))
def test_corrupted_recording_is_kit_error_or_valid(tmp_path, originals, suffix, muts):
    path = tmp_path / f"f{suffix}"
    path.write_bytes(mutate(originals[suffix], muts))
    if suffix == ".csv":
        path.with_suffix(".json").write_bytes(originals[".json"])
    check_read(path)


@FUZZ
@given(muts=st.lists(mutation, min_size=1, max_size=4))
def test_corrupted_sidecar_is_kit_error_or_valid(tmp_path, originals, muts):
    path = tmp_path / "s.csv"
    path.write_bytes(originals[".csv"])
    path.with_suffix(".json").write_bytes(mutate(originals[".json"], muts))
    check_read(path)


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sidecar=st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                            lambda kids: st.lists(kids, max_size=3) | st.dictionaries(st.text(max_size=5), kids,
                                                                                      max_size=3),
                            max_leaves=8))
def test_arbitrary_json_sidecar(tmp_path, originals, sidecar):
    path = tmp_path / "j.csv"
    path.write_bytes(originals[".csv"])
    try:
        text = json.dumps(sidecar)
    except ValueError:
        return
    path.with_suffix(".json").write_text(text)
    check_read(path)


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=40, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data(), n=st.integers(1, 12), suffix=st.sampled_from([".csv", ".parquet", ".tdms"]))
def test_any_valid_frame_round_trips_exactly(tmp_path, data, n, suffix):
    steps = data.draw(st.lists(st.floats(1e-9, 1e3), min_size=n, max_size=n))
    t0 = data.draw(st.floats(-1e6, 1e6))
    t = t0 + np.cumsum(steps)
    if np.any(np.diff(t) <= 0):  # float addition can merge instants: not a valid frame
        return
    cols = {"t_s": t}
    for c in REQUIRED_COLUMNS:
        if c not in ("t_s", "enabled"):
            cols[c] = np.array(data.draw(st.lists(finite, min_size=n, max_size=n)))
    cols["enabled"] = np.array(data.draw(st.lists(st.integers(0, 1), min_size=n, max_size=n)))
    cols["label"] = data.draw(st.lists(st.text("ab,\"\n x;é", min_size=1, max_size=6).map(lambda s: "x" + s),
                                       min_size=n, max_size=n))
    df = pd.DataFrame(cols)
    sidecar = {**SIDECAR, "rate_note": data.draw(st.text(max_size=10)), "k": data.draw(finite)}
    path = tmp_path / f"rt{suffix}"
    write_recording(df, sidecar, path)
    rec = read_recording(path)
    for c in REQUIRED_COLUMNS:
        a, b = rec.data[c].to_numpy(dtype=float), df[c].to_numpy(dtype=float)
        assert np.array_equal(a, b) and np.array_equal(np.signbit(a), np.signbit(b)), c  # -0.0 kept
    assert [str(x) for x in rec.data["label"]] == list(df["label"])
    assert rec.sidecar == sidecar
