"""The kit's file readers fuzzed with hypothesis (issue 7): every malformed input raises KitError naming
the file, never another exception, never a hang.

Beyond tests/test_recording_fuzz.py (random byte mutations of recordings): structured, format-aware
corruptions of recordings (CSV cells, headers, row order, duplicate columns; sidecar keys and types;
Parquet metadata and column types; TDMS channels), byte and header-field mutations of stimulus and
vector files in every codec, manifests, calibration files, set-point curve files, schedules and the
firmware's reply stream; a decompression bomb and a huge header tick count must be refused without
allocating their size. A reader that raises anything but KitError is a finding for its owner: the
test that shows it is marked xfail(strict=True) with the reason until it is fixed (the findings of
this session, all fixed by their owners within it, are listed in docs/bad_input.md).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from ref.errors import KitError
from tests.fuzz_support import byte_mutation as mutation, mutate, time_limit

FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def read_or_kit_error(reader: Callable[[Path], object], path: Path, names: tuple[str, ...] = ()) -> object | None:
    """The reader's result, or None after a KitError that names the file (or one of ``names``).
    Any other exception propagates and fails the test."""
    with time_limit():
        try:
            return reader(path)
        except KitError as exc:
            msg = str(exc)
            assert any(n in msg for n in (path.name, *names)), f"KitError does not name the file: {msg}"
            assert exc.message.strip(), "KitError without a message"
            return None


# ---- recordings: structured corruptions -----------------------------------------------------
def _frame(n: int = 60) -> pd.DataFrame:
    from ref.recording import REQUIRED_COLUMNS

    rng = np.random.default_rng(5)
    cols = {c: rng.normal(100, 10, n) for c in REQUIRED_COLUMNS}
    cols.update(t_s=np.arange(n) / 512.0, enabled=np.ones(n, dtype=int))
    return pd.DataFrame(cols)


def _sidecar() -> dict:
    from ref.recording import FORMAT_ID

    return {"format": FORMAT_ID, "sample_rate_hz": 512, "notes": "fuzz"}


@pytest.fixture(scope="module")
def rec_csv(tmp_path_factory) -> tuple[str, str]:
    from ref.recording import write_recording

    d = tmp_path_factory.mktemp("rec")
    write_recording(_frame(), _sidecar(), d / "r.csv")
    return (d / "r.csv").read_text(), (d / "r.json").read_text()


CELL_JUNK = st.sampled_from(["", "nan", "NaN", "inf", "-inf", "1e999", "abc", "1,5", "0x10", " ", "\"", "--1",
                             "1e-400", "True", "None", "null", "2.0.0", "\u00a0", "１"])


csv_edit = st.one_of(
    st.tuples(st.just("cell"), st.integers(0, 10_000), st.integers(0, 20), CELL_JUNK),
    st.tuples(st.just("swap_rows"), st.integers(1, 10_000), st.integers(1, 10_000), st.just("")),
    st.tuples(st.just("dup_row"), st.integers(1, 10_000), st.just(0), st.just("")),
    st.tuples(st.just("header"), st.integers(0, 20), st.just(0),
              st.sampled_from(["", "t_s", "p_fluid_mmHg", "enabled", "x", "T_S", " t_s", "t_s "])),
    st.tuples(st.just("drop_col"), st.integers(0, 20), st.just(0), st.just("")),
    st.tuples(st.just("extra_field"), st.integers(0, 10_000), st.just(0), CELL_JUNK),
    st.tuples(st.just("short_row"), st.integers(1, 10_000), st.just(0), st.just("")),
    st.tuples(st.just("prefix"), st.just(0), st.just(0), st.sampled_from(["\ufeff", "#c\n", "\n", "sep=,\n", "\x00"])),
    st.tuples(st.just("delimiter"), st.just(0), st.just(0), st.sampled_from([";", "\t", " "])),
    st.tuples(st.just("crlf"), st.just(0), st.just(0), st.just("")),
)


def edit_csv(text: str, edits: list) -> str:
    lines = text.splitlines()
    for kind, a, b, s in edits:
        if not lines:
            break
        rows = [ln.split(",") for ln in lines]
        if kind == "cell":
            r = a % len(rows)
            rows[r][b % len(rows[r])] = s
        elif kind == "swap_rows" and len(rows) > 2:
            i, j = 1 + a % (len(rows) - 1), 1 + b % (len(rows) - 1)
            rows[i], rows[j] = rows[j], rows[i]
        elif kind == "dup_row" and len(rows) > 1:
            i = 1 + a % (len(rows) - 1)
            rows.insert(i, list(rows[i]))
        elif kind == "header":
            rows[0][a % len(rows[0])] = s
        elif kind == "drop_col":
            c = a % len(rows[0])
            rows = [r[:c] + r[c + 1:] for r in rows]
        elif kind == "extra_field":
            rows[a % len(rows)].append(s)
        elif kind == "short_row" and len(rows) > 1:
            i = 1 + a % (len(rows) - 1)
            rows[i] = rows[i][:-1]
        lines = [",".join(r) for r in rows]
        if kind == "prefix":
            lines[0] = s + lines[0]
        elif kind == "delimiter":
            lines = [ln.replace(",", s) for ln in lines]
        elif kind == "crlf":
            return "\r\n".join(lines) + "\r\n"
    return "\n".join(lines) + "\n"


@FUZZ
@given(edits=st.lists(csv_edit, min_size=1, max_size=3))
def test_recording_csv_structured_corruption(tmp_path, rec_csv, edits):
    from ref.recording import read_recording

    path = tmp_path / "c.csv"
    path.write_text(edit_csv(rec_csv[0], edits))
    path.with_suffix(".json").write_text(rec_csv[1])
    rec = read_or_kit_error(read_recording, path, ("c.json",))
    if rec is not None:  # what survives must still be a valid recording
        t = rec.data["t_s"].to_numpy()
        assert np.all(np.diff(t) > 0) and np.isfinite(rec.data.drop(columns=[]).select_dtypes("number")
                                                      [list(rec.data.columns[:9])]).all().all()


JSONISH = st.recursive(st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats() | st.text(max_size=6),
                       lambda kids: st.lists(kids, max_size=3) | st.dictionaries(st.text(max_size=4), kids,
                                                                                 max_size=3), max_leaves=6)
sidecar_edit = st.one_of(
    st.tuples(st.just("del"), st.sampled_from(["format", "sample_rate_hz", "notes"]), JSONISH),
    st.tuples(st.just("set"), st.sampled_from(["format", "sample_rate_hz", "notes", "units", "columns", "pump"]),
              JSONISH),
    st.tuples(st.just("set"), st.just("sample_rate_hz"),
              st.sampled_from([0, -512, 1e-300, 1e308, "512", True, [512], None, 511.9999, 2**64])),
)


@FUZZ
@given(edits=st.lists(sidecar_edit, min_size=1, max_size=3), wrap=st.sampled_from(["dict", "list", "scalar",
                                                                                     "nan", "dup"]))
def test_recording_sidecar_structured_corruption(tmp_path, rec_csv, edits, wrap):
    from ref.recording import read_recording

    side = json.loads(rec_csv[1])
    for kind, key, val in edits:
        if kind == "del":
            side.pop(key, None)
        else:
            side[key] = val
    try:
        text = json.dumps(side)
    except ValueError:
        return
    if wrap == "list":
        text = f"[{text}]"
    elif wrap == "scalar":
        text = "512"
    elif wrap == "nan":
        text = text.replace("512", "NaN", 1)
    elif wrap == "dup":
        text = text[:-1] + ', "format": "other"}' if text.endswith("}") else text
    path = tmp_path / "s.csv"
    path.write_text(rec_csv[0])
    path.with_suffix(".json").write_text(text)
    read_or_kit_error(read_recording, path, ("s.json",))


def test_recording_missing_sidecar_and_missing_file(tmp_path, rec_csv):
    from ref.recording import read_recording

    path = tmp_path / "m.csv"
    path.write_text(rec_csv[0])
    assert read_or_kit_error(read_recording, path, ("m.json",)) is None
    assert read_or_kit_error(read_recording, tmp_path / "absent.parquet") is None
    (tmp_path / "dir.csv").mkdir()
    assert read_or_kit_error(read_recording, tmp_path / "dir.csv", ("dir.json",)) is None
    assert read_or_kit_error(read_recording, tmp_path / "x.txt") is None


@pytest.fixture(scope="module")
def rec_binary(tmp_path_factory) -> dict[str, bytes]:
    from ref.recording import write_recording

    d = tmp_path_factory.mktemp("recb")
    out = {}
    for suffix in (".parquet", ".tdms"):
        write_recording(_frame(), _sidecar(), d / f"r{suffix}")
        out[suffix] = (d / f"r{suffix}").read_bytes()
    return out


def _parquet_variant(kind: str, path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ref.recording import PARQUET_META_KEY

    df = _frame(20)
    meta = {PARQUET_META_KEY: json.dumps(_sidecar()).encode()}
    if kind == "no_meta":
        meta = {}
    elif kind == "meta_not_json":
        meta = {PARQUET_META_KEY: b"{not json"}
    elif kind == "meta_not_utf8":
        meta = {PARQUET_META_KEY: b"\xff\xfe\x00"}
    elif kind == "meta_list":
        meta = {PARQUET_META_KEY: b"[1,2]"}
    elif kind == "string_column":
        df["p_fluid_mmHg"] = df["p_fluid_mmHg"].astype(str)  # numeric text alone would be fine (as in CSV)
        df.loc[4, "p_fluid_mmHg"] = "abc"
    elif kind == "null_values":
        df.loc[3, "w_mm"] = None
    elif kind == "bool_enabled":
        df["enabled"] = df["enabled"].astype(bool)
    elif kind == "enabled_2":
        df.loc[2, "enabled"] = 2
    elif kind == "time_backwards":
        df.loc[5, "t_s"] = -1.0
    elif kind == "missing_column":
        df = df.drop(columns=["q_in_Lmin"])
    elif kind == "empty":
        df = df.iloc[:0]
    elif kind == "nested_column":
        df["extra"] = [[1, 2]] * len(df)
    elif kind == "timestamp_time":
        df["t_s"] = pd.date_range("2026-01-01", periods=len(df), freq="ms")
    table = pa.Table.from_pandas(df, preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **meta} if meta else
                                          {k: v for k, v in (table.schema.metadata or {}).items()
                                           if k != PARQUET_META_KEY})
    pq.write_table(table, path)


@pytest.mark.parametrize("kind", ["no_meta", "meta_not_json", "meta_not_utf8", "meta_list", "string_column",
                                  "null_values", "bool_enabled", "enabled_2", "time_backwards", "missing_column",
                                  "empty", "nested_column", "timestamp_time"])
def test_recording_parquet_structural_variants(tmp_path, kind):
    from ref.recording import read_recording

    path = tmp_path / f"{kind}.parquet"
    _parquet_variant(kind, path)
    rec = read_or_kit_error(read_recording, path)
    if kind not in ("bool_enabled", "nested_column"):
        assert rec is None, f"{kind}: a malformed Parquet recording was accepted"


@FUZZ
@given(muts=st.lists(mutation, min_size=1, max_size=3), suffix=st.sampled_from([".parquet", ".tdms"]),
       where=st.sampled_from(["head", "tail", "any"]))
def test_recording_binary_localised_mutations(tmp_path, rec_binary, muts, suffix, where):
    # Mutations aimed at the file's head or its footer/metadata (where the format's structure lives),
    # which uniform random positions rarely hit.
    from ref.recording import read_recording

    blob = rec_binary[suffix]
    if where == "head":
        muts = [(k, w * 0.05, a) for k, w, a in muts]
    elif where == "tail":
        muts = [(k, 0.9 + w * 0.1, a) for k, w, a in muts]
    path = tmp_path / f"b{suffix}"
    path.write_bytes(mutate(blob, muts))
    read_or_kit_error(read_recording, path)


# ---- stimulus and vector files ----------------------------------------------------------------
@pytest.fixture(scope="module")
def golden_files() -> dict[str, bytes]:
    from golden import protocol as P
    from golden.stimulus import CODEC_LZMA, CODEC_RAW, CODEC_ZLIB, Stimulus, encode_stimulus, tick_stream_bytes
    from golden.vectors import encode_vectors

    rng = np.random.default_rng(1)
    host = P.encode_set_enable(1) + P.encode_read_state()
    stim = Stimulus(adc=rng.integers(0, 1024, (40, 3)).astype(np.uint16),
                    host_offsets=np.array([0] + [len(host)] * 40, dtype=np.int64), host=host, meta={"n": "fuzz"})
    out = {f"stim{c}": encode_stimulus(stim, c) for c in (CODEC_RAW, CODEC_ZLIB, CODEC_LZMA)}
    # A vector stream: 40 records of 19 bytes, no replies.
    rec = b"".join(struct.pack("<HihhhHhhB", 1972, 0, 100, 3200, 3100, 0, 5000, 100, 0) for _ in range(40))
    out.update({f"vec{c}": encode_vectors(40, rec, {"x": 1}, c) for c in (CODEC_RAW, CODEC_ZLIB, CODEC_LZMA)})
    assert len(tick_stream_bytes(stim)) == 40 * 7 + len(host)
    return out


header_edit = st.tuples(st.sampled_from(["version", "codec", "reserved", "reserved2", "n_ticks", "stream_len",
                                         "meta_len"]),
                        st.sampled_from([0, 1, 2, 3, 39, 41, 255, 65535, 2**31, 2**32 - 1]))
_HDR_FIELDS = {"version": ("<H", 6), "codec": ("<B", 8), "reserved": ("<B", 9), "reserved2": ("<H", 10),
               "n_ticks": ("<I", 12), "stream_len": ("<I", 16), "meta_len": ("<I", 20)}


def _edit_header(blob: bytes, edits: list) -> bytes:
    b = bytearray(blob)
    for name, val in edits:
        fmt, at = _HDR_FIELDS[name]
        b[at:at + struct.calcsize(fmt)] = struct.pack(fmt, val % (1 << (8 * struct.calcsize(fmt))))
    return bytes(b)


def _golden_readers():
    from golden.stimulus import raw_file_bytes, read_stimulus
    from golden.vectors import read_raw_records, read_vectors

    return {"stim": [read_stimulus, raw_file_bytes], "vec": [read_vectors, read_raw_records]}


# n_ticks = 2^32-1 or 2^31 with a short stream: the reader must refuse it (naming n_ticks), not try
# to allocate a per-tick array of that length.
@FUZZ
@given(muts=st.lists(mutation, min_size=1, max_size=3), which=st.sampled_from(["stim0", "stim1", "stim2", "vec0",
                                                                               "vec1", "vec2"]))
def test_stimulus_and_vector_byte_mutations(tmp_path, golden_files, muts, which):
    path = tmp_path / f"{which}.bin"
    path.write_bytes(mutate(golden_files[which], muts))
    for reader in _golden_readers()[which[:-1]]:
        read_or_kit_error(reader, path)


@FUZZ
@given(edits=st.lists(header_edit, min_size=1, max_size=2),
       which=st.sampled_from(["stim0", "stim1", "stim2", "vec0", "vec1", "vec2"]))
def test_stimulus_and_vector_header_fields(tmp_path, golden_files, edits, which):
    path = tmp_path / f"{which}.bin"
    path.write_bytes(_edit_header(golden_files[which], edits))
    read_or_kit_error(_golden_readers()[which[:-1]][0], path)


@pytest.fixture(scope="module")
def lzma_bomb() -> bytes:
    import lzma

    return lzma.compress(b"\0" * (64 << 20), preset=1)  # 64 MiB of zeros in ~10 KB


# Found by this file at 02:21 (the whole stream was inflated before the stream_len check), fixed by FIRMWARE.
@pytest.mark.parametrize("which", ["stim", "vec"])
def test_decompression_bomb_is_refused_without_inflating_it(tmp_path, lzma_bomb, which):
    import tracemalloc

    from golden.stimulus import CODEC_LZMA, HEADER, VERSION
    from golden.stimulus import MAGIC as STIM_MAGIC
    from golden.vectors import MAGIC as VEC_MAGIC

    magic = STIM_MAGIC if which == "stim" else VEC_MAGIC
    path = tmp_path / f"bomb.{which}"
    path.write_bytes(HEADER.pack(magic, VERSION, CODEC_LZMA, 0, 0, 1, 7, 0) + lzma_bomb)
    tracemalloc.start()
    try:
        assert read_or_kit_error(_golden_readers()[which][0], path) is None
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 << 20, f"reader allocated {peak / 2**20:.0f} MiB for a {path.stat().st_size}-byte file"


# Found by this file at 02:22 (np.empty(n_ticks) before reading the stream: MemoryError), fixed by FIRMWARE.
@pytest.mark.parametrize("which,n_ticks", [("stim", 2**32 - 1), ("stim", 2**31), ("vec", 2**32 - 1), ("vec", 2**31)])
def test_huge_n_ticks_is_refused_cheaply(tmp_path, which, n_ticks):
    import tracemalloc

    from golden.stimulus import CODEC_RAW, HEADER, VERSION
    from golden.stimulus import MAGIC as STIM_MAGIC
    from golden.vectors import MAGIC as VEC_MAGIC

    raw = b"\0" * 70  # 10 tick records / 3 vector records and a bit
    path = tmp_path / f"huge.{which}"
    path.write_bytes(HEADER.pack(STIM_MAGIC if which == "stim" else VEC_MAGIC, VERSION, CODEC_RAW, 0, 0, n_ticks,
                                 len(raw), 0) + raw)
    tracemalloc.start()
    try:
        assert read_or_kit_error(_golden_readers()[which][0], path) is None
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 << 20, f"reader reserved {peak / 2**20:.0f} MiB for a {path.stat().st_size}-byte file"


@pytest.mark.parametrize("which", ["stim", "vec"])
def test_readers_on_a_missing_file(tmp_path, which):
    assert read_or_kit_error(_golden_readers()[which][0], tmp_path / "absent.bin") is None


# The raw readers used by golden.build.run_harness_raw and `golden check` (found raising FileNotFoundError
# by this file at 02:02, fixed by FIRMWARE).
def test_raw_file_bytes_on_a_missing_file(tmp_path):
    from golden.stimulus import raw_file_bytes

    assert read_or_kit_error(raw_file_bytes, tmp_path / "absent.stim") is None


def test_read_raw_records_on_a_missing_file(tmp_path):
    from golden.vectors import read_raw_records

    assert read_or_kit_error(read_raw_records, tmp_path / "absent.vec") is None


@FUZZ
@given(raw=st.binary(max_size=300), n=st.one_of(st.none(), st.integers(0, 50)))
def test_decode_records_arbitrary_bytes(raw, n):
    from golden.vectors import decode_records

    with time_limit():
        try:
            decode_records(raw, n, "records.bin")
        except KitError as exc:
            assert "records.bin" in str(exc)


@FUZZ
@given(raw=st.binary(max_size=200))
def test_parse_replies_arbitrary_bytes(raw):
    from golden.protocol import parse_replies

    with time_limit():
        try:
            parse_replies(raw, "replies.bin")
        except KitError as exc:
            assert "replies.bin" in str(exc)


# ---- manifests ---------------------------------------------------------------------------------
MANIFEST_OK = {"format": None, "firmware_sources": {}, "generated": {}, "sets": []}


@FUZZ
@given(muts=st.lists(mutation, min_size=1, max_size=3))
def test_manifest_byte_mutations(tmp_path, muts):
    from golden.manifest import FORMAT, MANIFEST_NAME, load_manifest

    text = json.dumps({**MANIFEST_OK, "format": FORMAT}, indent=2).encode()
    blob = mutate(text, muts)
    d = tmp_path / "v"
    d.mkdir(exist_ok=True)
    (d / MANIFEST_NAME).write_bytes(blob)
    read_or_kit_error(lambda p: load_manifest(p.parent), d / MANIFEST_NAME)


@pytest.mark.parametrize("content", [b"", b"[]", b"{}", b"null", b'{"format": 1}', b'{"format": "x"}',
                                     b'{"format": "x"' + b" " * 100, b"\xff\xfe{}"])
def test_manifest_structural(tmp_path, content):
    from golden.manifest import MANIFEST_NAME, load_manifest

    (tmp_path / MANIFEST_NAME).write_bytes(content)
    assert read_or_kit_error(lambda p: load_manifest(p.parent), tmp_path / MANIFEST_NAME) is None


# Found by this file at 02:02 (UnicodeDecodeError), fixed by FIRMWARE.
def test_manifest_not_utf8(tmp_path):
    from golden.manifest import MANIFEST_NAME, load_manifest

    (tmp_path / MANIFEST_NAME).write_bytes(b'{"format": "\xff"}')
    assert read_or_kit_error(lambda p: load_manifest(p.parent), tmp_path / MANIFEST_NAME) is None


# ---- calibration, curves, schedules -------------------------------------------------------------
@FUZZ
@given(muts=st.lists(mutation, min_size=1, max_size=3))
def test_calibration_byte_mutations(tmp_path, muts):
    from ref.membrane_calibration import example_calibration_csv, read_calibration

    path = tmp_path / "cal.csv"
    path.write_bytes(mutate(example_calibration_csv().encode(), muts))
    read_or_kit_error(read_calibration, path)


@FUZZ
@given(edits=st.lists(csv_edit, min_size=1, max_size=3))
def test_calibration_structured(tmp_path, edits):
    from ref.membrane_calibration import example_calibration_csv, read_calibration

    path = tmp_path / "cal.csv"
    path.write_text(edit_csv(example_calibration_csv(), edits))
    read_or_kit_error(read_calibration, path)


CURVES = sorted((Path(__file__).resolve().parents[1] / "ref" / "data" / "curves").glob("*.json"))


@FUZZ
@given(muts=st.lists(mutation, min_size=1, max_size=3), idx=st.integers(0, 100))
def test_curve_file_byte_mutations(tmp_path, muts, idx):
    from ref.setpoint_curves import load_curve_file

    src = CURVES[idx % len(CURVES)]
    path = tmp_path / src.name
    path.write_bytes(mutate(src.read_bytes(), muts))
    read_or_kit_error(load_curve_file, path)


@FUZZ
@given(idx=st.integers(0, 100), key=st.text(min_size=1, max_size=12), val=JSONISH, drop=st.booleans())
def test_curve_file_structured(tmp_path, idx, key, val, drop):
    from ref.setpoint_curves import load_curve_file

    src = CURVES[idx % len(CURVES)]
    d = json.loads(src.read_text())
    keys = sorted(d)
    if drop:
        d.pop(keys[len(key) % len(keys)], None)
    else:
        d[keys[len(key) % len(keys)]] = val
    try:
        text = json.dumps(d)
    except ValueError:
        return
    path = tmp_path / src.name
    path.write_text(text)
    read_or_kit_error(load_curve_file, path)


# Found by this file at 02:02 (TypeError: unhashable type), fixed by RECORDING.
def test_curve_kind_unhashable(tmp_path):
    from ref.setpoint_curves import load_curve_file

    path = tmp_path / "k.json"
    path.write_text(json.dumps({"kind": ["linear"], "slope_mL_per_mmHg": 1.0, "intercept_mL": 100.0}))
    assert read_or_kit_error(load_curve_file, path) is None


@FUZZ
@given(edits=st.lists(csv_edit, min_size=1, max_size=3))
def test_curve_csv_structured(tmp_path, edits):
    from ref.setpoint_curves import load_curve_file

    base = "p_mmHg,v_mL\n0,60\n50,100\n100,150\n200,250\n"
    path = tmp_path / "pts.csv"
    path.write_text(edit_csv(base, edits))
    read_or_kit_error(load_curve_file, path)


SCHEDULES = sorted((Path(__file__).resolve().parents[1] / "ref" / "data").glob("*.toml"))


@FUZZ
@given(muts=st.lists(mutation, min_size=1, max_size=3), idx=st.integers(0, 10))
def test_schedule_byte_mutations(tmp_path, muts, idx):
    from ref.schedule import load_schedule

    src = SCHEDULES[idx % len(SCHEDULES)]
    path = tmp_path / src.name
    path.write_bytes(mutate(src.read_bytes(), muts))
    read_or_kit_error(load_schedule, path)


def test_schedule_not_utf8(tmp_path):
    from ref.schedule import load_schedule

    path = tmp_path / "s.toml"
    path.write_bytes(b"duration_s = 1.0\n# \xff\n")
    assert read_or_kit_error(load_schedule, path) is None


@FUZZ
@given(key=st.sampled_from(["duration_s", "seed", "settle_s", "logger_phase_s", "noise", "initial", "pump",
                            "orifice", "events", "unknown"]), val=JSONISH)
def test_schedule_json_structured(tmp_path, key, val):
    from ref.schedule import load_schedule

    import tomllib

    base = tomllib.loads(SCHEDULES[-1].read_text())
    base[key] = val
    try:
        text = json.dumps(base)
    except ValueError:
        return
    path = tmp_path / "sched.json"
    path.write_text(text)
    read_or_kit_error(load_schedule, path)
