"""golden.protocol: CRC, frame encoder, reply decoder; agreement with the firmware's CRC."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings, strategies as st

from golden import protocol as P
from ref.errors import KitError
from tests.conftest import require_tool


def _crc8_reference(data: bytes) -> int:
    """Polynomial division over GF(2), written independently of golden.protocol.crc8."""
    reg = 0
    for bit in "".join(f"{b:08b}" for b in data) + "0" * 8:  # message * x^8 mod (x^8+x^2+x+1)
        reg = (reg << 1) | int(bit)
        if reg & 0x100:
            reg ^= 0x107
    return reg


def test_crc8_check_value():
    # CRC-8/SMBUS catalogue check value for "123456789".
    assert P.crc8(b"123456789") == 0xF4


@given(st.binary(max_size=40))
def test_crc8_matches_polynomial_division(data):
    assert P.crc8(data) == _crc8_reference(data)


@given(st.integers(0, 255), st.binary(max_size=P.MAX_PAYLOAD))
def test_frame_layout_and_residue(cmd, payload):
    f = P.frame(cmd, payload)
    assert f[0] == 0xA5 and f[1] == len(payload) and f[2] == cmd and f[3:-1] == payload
    assert P.crc8(f[1:]) == 0  # appending the CRC leaves a zero remainder


@settings(max_examples=50)
@given(st.lists(st.tuples(st.integers(0, 255), st.binary(max_size=30)), max_size=6))
def test_parse_replies_round_trip(frames):
    data = b"".join(P.frame(c, p) for c, p in frames)
    got = P.parse_replies(data)
    assert [(r.cmd, r.payload) for r in got] == frames


@pytest.mark.parametrize("bad, what", [
    (b"\x00", "start byte"), (b"\xa5\x02", "truncated"), (b"\xa5\x02\xff\x01", "truncated"),
    (P.nak(1, 1)[:-1] + b"\x00", "CRC"),
])
def test_parse_replies_refuses_malformed(bad, what):
    with pytest.raises(KitError, match=what):
        P.parse_replies(bad, source="x.bin")


def test_encoders_pack_little_endian():
    f = P.encode_set_curve(0.8, 100.0)
    assert f[2] == P.CMD_SET_CURVE and struct.unpack("<Hh", f[3:7]) == (round(0.8 * 4096), 6400)
    assert P.encode_set_curve(3277, 6400, q=True) == f
    assert struct.unpack("<i", P.encode_set_integrator(-5)[3:7]) == (-5,)
    assert P.encode_table_entry(7, -2)[3:6] == bytes([7]) + struct.pack("<h", -2)
    assert P.encode_read_table_entry(64)[1:4] == bytes([1, P.CMD_READ_TABLE_ENTRY, 64])


def test_set_curve_range_checked():
    with pytest.raises(KitError, match="slope"):
        P.encode_set_curve(5.01, 100.0)
    with pytest.raises(KitError, match="intercept"):
        P.encode_set_curve(1.0, 300.5)
    P.encode_set_curve(5.0, 300.0)  # the limits themselves are allowed


def test_table_check_names_the_entry():
    good = list(range(3200, 3200 + 65 * 10, 10))
    assert P.check_table(good) == good
    with pytest.raises(KitError, match=r"entry\[3\]"):
        P.check_table(good[:3] + [good[2] - 1] + good[4:])
    with pytest.raises(KitError, match=r"entry\[0\]"):
        P.check_table([3199] + good[1:])
    with pytest.raises(KitError, match="65 entries"):
        P.check_table(good[:64])
    frames = P.encode_table_load(good)
    assert len(frames) == 67 and frames[0] == P.encode_table_begin() and frames[-1] == P.encode_table_commit()


def test_state_struct_matches_field_list():
    assert len(P.STATE_FIELDS) == len(P.STATE_STRUCT.format) - 1
    assert P.STATE_LEN == 29


def test_firmware_crc_is_the_python_crc():
    require_tool("gcc")
    from golden.build import Firmware
    import ctypes

    fw = Firmware()
    fn = fw.lib.ck_crc8_update
    fn.restype, fn.argtypes = ctypes.c_uint8, [ctypes.c_uint8, ctypes.c_uint8]
    for crc in range(0, 256, 7):  # a table CRC: update(crc, b) is the CRC of the one byte crc ^ b
        for b in range(256):
            assert fn(crc, b) == P.crc8(bytes([crc ^ b]))
    data = bytes(range(256)) * 2
    c = 0
    for b in data:
        c = fn(c, b)
    assert c == P.crc8(data)
