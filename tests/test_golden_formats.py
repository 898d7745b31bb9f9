"""Stimulus and vector files: round trips, and every kind of bad input refused with file, tick and field."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from golden import stimulus as S
from golden import vectors as V
from golden.stimulus import Stimulus, StimulusBuilder
from ref.errors import KitError


def small_stim() -> Stimulus:
    b = StimulusBuilder({"set": "t"})
    b.tick(1, 2, 3)
    b.send(b"\xa5\x00\x04\x1c")
    b.tick(1023, 0, 512)
    b.tick(0, 0, 0)
    return b.build()


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 1023), st.integers(0, 1023), st.integers(0, 1023), st.binary(max_size=20)),
                max_size=30), st.sampled_from([S.CODEC_RAW, S.CODEC_ZLIB, S.CODEC_LZMA]))
def test_stimulus_round_trip(tmp_path_factory, ticks, codec):
    b = StimulusBuilder({"k": 1})
    for a0, a1, a2, host in ticks:
        b.send(host)
        b.tick(a0, a1, a2)
    stim = b.build()
    p = tmp_path_factory.mktemp("s") / "x.stim"
    S.write_stimulus(p, stim, codec)
    back = S.read_stimulus(p)
    assert back.n_ticks == len(ticks) and back.meta == {"k": 1}
    for t, (a0, a1, a2, host) in enumerate(ticks):
        assert tuple(int(x) for x in back.adc[t]) == (a0, a1, a2) and back.host_bytes(t) == host
    # the raw stream is the C_API layout, byte for byte
    raw = S.tick_stream_bytes(stim)
    want = b"".join(struct.pack("<HHHB", a0, a1, a2, len(h)) + h for a0, a1, a2, h in ticks)
    assert raw == want


def _raw_file(stream: bytes, n_ticks: int, magic: bytes = S.MAGIC, version: int = 1, codec: int = 0) -> bytes:
    return S.HEADER.pack(magic, version, codec, 0, 0, n_ticks, len(stream), 0) + stream


@pytest.mark.parametrize("data, field, row", [
    (b"CKST", "magic", None),
    (_raw_file(b"", 0, magic=b"NOTSTM"), "magic", None),
    (_raw_file(b"", 0, version=2), "version", None),
    (_raw_file(b"", 0, codec=7), "codec", None),
    (_raw_file(struct.pack("<HHHB", 1, 2, 3, 0)[:5], 1), "adc_fluid", 0),
    (_raw_file(struct.pack("<HHHB", 1, 2, 3, 0) + struct.pack("<HHHB", 1, 1024, 3, 0), 2), "adc_air", 1),
    (_raw_file(struct.pack("<HHHB", 1, 2, 3, 4) + b"\x00", 1), "host_bytes", 0),
    (_raw_file(struct.pack("<HHHB", 1, 2, 3, 0) + b"\x00", 1), "n_ticks", 1),
])
def test_bad_stimulus_refused(tmp_path, data, field, row):
    p = tmp_path / "bad.stim"
    p.write_bytes(data)
    with pytest.raises(KitError) as ei:
        S.read_stimulus(p)
    assert ei.value.file == str(p) and ei.value.field == field and ei.value.row == row


def test_truncated_compressed_stimulus(tmp_path):
    p = tmp_path / "t.stim"
    S.write_stimulus(p, small_stim(), S.CODEC_LZMA)
    p.write_bytes(p.read_bytes()[:-5])
    with pytest.raises(KitError, match="corrupt|truncated"):
        S.read_stimulus(p)


def test_builder_refuses_out_of_range_codes():
    b = StimulusBuilder()
    b.tick(0, 0, 0)
    b.tick(0, 1024, 0)
    with pytest.raises(KitError) as ei:
        b.build()
    assert ei.value.row == 1 and ei.value.field == "adc_air"


def _record(dac=1, integ=-2, v=3, vs=4, e=-5, flags=6, pf=-7, pa=8, replies=b"") -> bytes:
    return struct.pack("<HihhhHhhB", dac, integ, v, vs, e, flags, pf, pa, len(replies)) + replies


def test_vector_records_decode():
    raw = _record() + _record(dac=4095, integ=2**31 - 1, replies=b"\xa5\x00\x84\x04") + _record(e=-32768)
    v = V.decode_records(raw, 3)
    assert list(v["dac"]) == [1, 4095, 1] and int(v["integ_q12_19"][1]) == 2**31 - 1
    assert int(v["e_q9_6"][2]) == -32768 and v.reply_bytes(1) == b"\xa5\x00\x84\x04" and v.reply_bytes(0) == b""
    assert v.raw == raw


def test_vector_file_round_trip_and_errors(tmp_path):
    raw = _record() + _record(replies=b"\x01\x02")
    p = tmp_path / "x.vec"
    V.write_vectors(p, 2, raw, {"set": "x"})
    assert V.read_vectors(p).raw == raw and V.read_raw_records(p) == (2, raw)
    with pytest.raises(KitError, match="records, header says"):
        V.write_vectors(tmp_path / "y.vec", 3, raw)
    assert not (tmp_path / "y.vec").exists()
    with pytest.raises(KitError) as ei:
        V.decode_records(raw[:-1], source="z.vec")
    assert ei.value.file == "z.vec" and ei.value.row == 1
    with pytest.raises(KitError, match="bad magic"):
        S.unpack_file(p.read_bytes(), S.MAGIC, str(p))  # a vector file is not a stimulus


def test_numpy_columns_have_native_types():
    v = V.decode_records(_record(integ=-(2**31)) * 3)
    assert v["integ_q12_19"].dtype == np.int32 and v["dac"].dtype == np.uint16
    assert int(v["integ_q12_19"][0]) == -(2**31)


def test_missing_files_are_kit_errors(tmp_path):
    for fn in (S.read_stimulus, S.raw_file_bytes, V.read_vectors, V.read_raw_records):
        with pytest.raises(KitError) as ei:
            fn(tmp_path / "missing.bin")
        assert ei.value.file == str(tmp_path / "missing.bin")
