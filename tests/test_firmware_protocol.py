"""The host protocol through the shared library: every NAK reason, 'changes nothing', table atomicity.

Expected reply bytes are built with golden.protocol's encoder from the
specification (PROTOCOL.md), not taken from the firmware.
"""

from __future__ import annotations

import struct

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from golden import protocol as P
from golden.vectors import decode_records
from ref.datapath_constants import build_constants
from tests.conftest import require_tool

C = build_constants().as_dict()
N = C["CK_SP_TABLE_LEN"]
OP = (419, 400, 500)


@pytest.fixture(scope="module")
def lib_path():
    require_tool("gcc")
    from golden.build import build_shared_lib

    return build_shared_lib()


def new_fw(lib_path):
    from golden.build import Firmware

    return Firmware(lib_path)


@pytest.fixture
def fw(lib_path):
    return new_fw(lib_path)


def exchange(fw, frames) -> bytes:
    """Send frames one at a time, draining the reply queue after each (a host reading its UART)."""
    out = b""
    for f in frames:
        fw.send(f)
        out += fw.pop_replies()
    return out


def table(offset: int = 0) -> list[int]:
    return [3200 + offset + 200 * j for j in range(N)]


def default_entry(j: int) -> int:
    """Entry j of the power-up curve, from the fill formula of docs/datapath.md."""
    p = ((j << 4) * C["CK_P_GAIN"] + C["CK_P_OFFSET"]) >> 16
    return C["CK_DEFAULT_INTERCEPT_Q9_6"] + ((C["CK_DEFAULT_SLOPE_Q4_12"] * p + 2048) >> 12)


def test_ack_payloads(fw):
    fw.send(P.encode_set_enable(1) + P.encode_table_begin() + P.encode_table_entry(0, 3200)
            + P.encode_read_table_entry(64) + P.encode_table_abort())
    got = fw.pop_replies()
    want = (P.ack(P.CMD_SET_ENABLE) + P.ack(P.CMD_TABLE_BEGIN) + P.ack(P.CMD_TABLE_ENTRY, b"\x00")
            + P.ack(P.CMD_READ_TABLE_ENTRY, bytes([64]) + struct.pack("<h", default_entry(64)))
            + P.ack(P.CMD_TABLE_ABORT))
    assert got == want


def test_read_state_matches_the_tick_record(fw):
    fw.send(P.encode_set_enable(1))
    fw.pop_replies()
    for _ in range(7):
        r = decode_records(fw.step(*OP))
    fw.send(P.encode_read_state())
    st_ = P.parse_replies(fw.pop_replies())[0].state()
    for k in ("dac", "integ_q12_19", "v_q9_6", "v_set_q9_6", "e_q9_6", "p_fluid_q9_6", "p_air_q9_6", "flags"):
        assert st_[k] == int(r[k][0]), k
    assert st_["tick"] == 7 and st_["version"] == P.PROTOCOL_VERSION
    assert (st_["slope_q4_12"], st_["intercept_q9_6"]) == (C["CK_DEFAULT_SLOPE_Q4_12"], C["CK_DEFAULT_INTERCEPT_Q9_6"])


def bad_frames() -> list[tuple[str, bytes, bytes]]:
    """(label, request bytes, the exact reply the specification demands)."""
    imax = C["CK_INTEG_MAX_Q12_19"]
    en = bytearray(P.encode_set_enable(1))
    en[-1] ^= 0x01
    pay = bytearray(P.encode_set_curve(1.0, 100.0))
    pay[3] ^= 0x80
    oor = [(P.encode_set_curve(C["CK_SLOPE_MAX_Q4_12"] + 1, 6400, q=True, check=False), P.CMD_SET_CURVE),
           (P.encode_set_curve(100, -1, q=True, check=False), P.CMD_SET_CURVE),
           (P.encode_set_curve(100, C["CK_INTERCEPT_MAX_Q9_6"] + 1, q=True, check=False), P.CMD_SET_CURVE),
           (P.encode_set_enable(2), P.CMD_SET_ENABLE),
           (P.encode_set_integrator(imax + 1), P.CMD_SET_INTEGRATOR),
           (P.encode_set_integrator(-imax - 1), P.CMD_SET_INTEGRATOR),
           (P.encode_read_table_entry(N), P.CMD_READ_TABLE_ENTRY)]
    out = [("bad CRC", bytes(en), P.nak(P.CMD_SET_ENABLE, P.NAK_BAD_CRC)),
           ("payload corrupted", bytes(pay), P.nak(P.CMD_SET_CURVE, P.NAK_BAD_CRC)),
           ("LEN above max", bytes([P.SOF, P.MAX_PAYLOAD + 1]), P.nak(0, P.NAK_BAD_LENGTH)),
           ("LEN not the command's", P.frame(P.CMD_SET_ENABLE, b"\x01\x00"), P.nak(P.CMD_SET_ENABLE, P.NAK_BAD_LENGTH)),
           ("LEN short", P.frame(P.CMD_SET_CURVE, b"\x01\x00\x00"), P.nak(P.CMD_SET_CURVE, P.NAK_BAD_LENGTH)),
           ("unknown command", P.frame(0x42, b"\x01"), P.nak(0x42, P.NAK_UNKNOWN_CMD)),
           ("reply code as request", P.frame(P.NAK, b""), P.nak(P.NAK, P.NAK_UNKNOWN_CMD))]
    out += [(f"out of range {k}", f, P.nak(cmd, P.NAK_OUT_OF_RANGE)) for k, (f, cmd) in enumerate(oor)]
    return out


@pytest.mark.parametrize("label, frame, want", bad_frames(), ids=[b[0] for b in bad_frames()])
def test_every_nak_reason_and_changes_nothing(lib_path, label, frame, want):
    """The bad frame gets exactly its NAK; afterwards the firmware behaves exactly as a twin
    that never saw it, in every state the frame could meet (idle, mid-load, mid-fill)."""
    for setup in (b"", P.encode_table_begin() + b"".join(P.encode_table_entry(j, 3200 + j) for j in range(10)),
                  P.encode_set_curve(2.0, 50.0)):
        a, b = new_fw(lib_path), new_fw(lib_path)
        for f in (a, b):
            f.send(P.encode_set_enable(1) + P.encode_set_integrator(77 << 19) + setup)
            f.step(*OP)
        a.send(frame)
        assert a.pop_replies() == want, label
        follow = (P.encode_read_state() + b"".join(P.encode_table_entry(j, 3200 + j) for j in range(10, N))
                  + P.encode_table_commit())
        for t in range(40):
            host = follow if t == 1 else (P.encode_read_state() if t % 9 == 0 else b"")
            adc = (OP[0] + t, OP[1], OP[2] - t)
            assert a.step(*adc, host) == b.step(*adc, host), (label, t)
        assert a.sp_table() == b.sp_table()


@pytest.mark.parametrize("frame, cmd", [(P.encode_table_entry(0, 3200), P.CMD_TABLE_ENTRY),
                                        (P.encode_table_commit(), P.CMD_TABLE_COMMIT)])
def test_sequence_outside_a_load_changes_nothing(lib_path, frame, cmd):
    a, b = new_fw(lib_path), new_fw(lib_path)
    for f in (a, b):
        f.step(*OP, P.encode_set_enable(1))
    a.send(frame)
    assert a.pop_replies() == P.nak(cmd, P.NAK_SEQUENCE)
    for t in range(30):
        host = P.encode_read_state() if t % 7 == 0 else b""
        assert a.step(OP[0] - t, OP[1], OP[2] + t, host) == b.step(OP[0] - t, OP[1], OP[2] + t, host)


def test_sequence_and_table_naks(fw):
    fw.send(P.encode_table_begin() + b"".join(P.encode_table_entry(j, v) for j, v in enumerate(table()[:3])))
    fw.pop_replies()
    fw.send(P.encode_table_entry(5, 4000))
    assert fw.pop_replies() == P.nak(P.CMD_TABLE_ENTRY, P.NAK_SEQUENCE)  # skipped 3, 4
    fw.send(P.encode_table_entry(2, 4000))
    assert fw.pop_replies() == P.nak(P.CMD_TABLE_ENTRY, P.NAK_SEQUENCE)  # repeated
    fw.send(P.encode_table_entry(3, 3199))
    assert fw.pop_replies() == P.nak(P.CMD_TABLE_ENTRY, P.NAK_OUT_OF_RANGE)  # below 50 mL
    fw.send(P.encode_table_entry(3, 19201))
    assert fw.pop_replies() == P.nak(P.CMD_TABLE_ENTRY, P.NAK_OUT_OF_RANGE)  # above 300 mL
    fw.send(P.encode_table_entry(N, 4000))
    assert fw.pop_replies() == P.nak(P.CMD_TABLE_ENTRY, P.NAK_OUT_OF_RANGE)  # index 65
    fw.send(P.encode_table_commit())
    assert fw.pop_replies() == P.nak(P.CMD_TABLE_COMMIT, P.NAK_TABLE_INCOMPLETE)
    fw.send(P.encode_set_curve(1.0, 100.0))
    assert fw.pop_replies() == P.nak(P.CMD_SET_CURVE, P.NAK_SEQUENCE)  # a load holds the staging table
    # the refusals left the load where it was: entry 3 is still the next one
    bad = table()
    bad[40] = bad[39] - 1
    assert exchange(fw, [P.encode_table_entry(j, bad[j]) for j in range(3, N)]) == b"".join(P.ack(P.CMD_TABLE_ENTRY, bytes([j])) for j in range(3, N))
    fw.send(P.encode_table_commit())
    assert fw.pop_replies() == P.nak(P.CMD_TABLE_COMMIT, P.NAK_TABLE_NOT_MONOTONE)
    assert fw.field("load_open") == 1 and fw.field("sp_pending") == 0
    fw.send(P.encode_table_abort() + P.encode_table_commit())
    assert fw.pop_replies() == P.ack(P.CMD_TABLE_ABORT) + P.nak(P.CMD_TABLE_COMMIT, P.NAK_SEQUENCE)


def test_begin_refused_while_a_curve_waits(fw):
    assert P.parse_replies(exchange(fw, P.encode_table_load(table()) + [P.encode_table_begin()]))[-1].reason \
        == P.NAK_SEQUENCE
    fw.step(*OP)
    fw.send(P.encode_set_curve(1.0, 100.0) + P.encode_table_begin())
    assert P.parse_replies(fw.pop_replies())[-1].reason == P.NAK_SEQUENCE  # mid-fill


def test_timeout_of_a_partial_frame(fw):
    f = P.encode_set_curve(1.0, 100.0)
    fw.send(f[:4])
    for t in range(1, C["CK_RX_TIMEOUT_TICKS"]):
        fw.tick(*OP)
        assert fw.pop_replies() == b"", t  # not yet
    fw.tick(*OP)
    assert fw.pop_replies() == P.nak(P.CMD_SET_CURVE, P.NAK_TIMEOUT)
    fw.send(f[4:])  # the rest alone is garbage: dropped without a reply
    assert fw.pop_replies() == b""
    fw.send(bytes([P.SOF, 2]))  # command not yet received
    for _ in range(C["CK_RX_TIMEOUT_TICKS"]):
        fw.tick(*OP)
    assert fw.pop_replies() == P.nak(0, P.NAK_TIMEOUT)


def test_frame_split_across_ticks_within_the_timeout(fw):
    f = P.encode_set_integrator(4242)
    fw.send(f[:1])
    for _ in range(C["CK_RX_TIMEOUT_TICKS"] - 1):
        fw.tick(*OP)
    fw.send(f[1:])
    assert fw.pop_replies() == P.ack(P.CMD_SET_INTEGRATOR)


def test_garbage_between_frames_is_dropped(fw):
    fw.send(b"\x00\x13\xff\x5a" + P.encode_set_enable(1) + b"\x01\x02" + P.encode_set_enable(0) + b"\xa4")
    assert fw.pop_replies() == P.ack(P.CMD_SET_ENABLE) * 2


def test_reply_queue_overflow(fw):
    rs_len = 4 + P.STATE_LEN
    fw.send(P.encode_read_state() * 3 + P.encode_set_enable(1) * 4)  # 3*33 + 4*4 = 115 bytes
    used = 3 * rs_len + 16
    assert used == 115 and P.TXQ_SIZE == 128
    fw.send(P.encode_read_state() * 3)
    # 13 free: NAK (6); 7 free: NAK; 1 free: lost
    got = P.parse_replies(fw.pop_replies())
    assert [r.reason for r in got[-2:]] == [P.NAK_OVERFLOW] * 2 and len(got) == 9
    assert fw.field("tx_lost") == 1
    fw.send(P.encode_read_state())
    assert P.parse_replies(fw.pop_replies())[0].state()["tx_lost"] == 1


def test_table_takes_effect_atomically_at_the_next_tick(fw):
    fw.send(P.encode_set_enable(1) + P.encode_set_integrator(100 << 19))
    old = fw.sp_table()
    r0 = decode_records(fw.step(*OP))
    new = table(13)
    frames = P.encode_table_load(new)
    for k, f in enumerate(frames):
        fw.send(f)
        if k % 8 == 0:  # ticks in the middle of the load run on the old curve
            r = decode_records(fw.step(*OP))
            assert int(r["v_set_q9_6"][0]) == int(r0["v_set_q9_6"][0]) and fw.sp_table() == old
    fw.pop_replies()
    fw.send(P.encode_read_table_entry(10))  # committed, not yet swapped: still the old entry
    assert fw.pop_replies() == P.ack(P.CMD_READ_TABLE_ENTRY, bytes([10]) + struct.pack("<h", old[10]))
    r = decode_records(fw.step(*OP))
    assert int(r["flags"][0]) & P.FLAG_CURVE_SWAPPED and fw.sp_table() == new
    code = OP[0]
    j, f = code >> 4, code & 15
    want = new[j] + ((new[j + 1] - new[j]) * f + 8) // 16  # interpolation, hand-computed
    assert int(r["v_set_q9_6"][0]) == min(max(want, 3200), 19200)
    assert fw.field("curve_kind") == P.CURVE_TABLE
    # the integrator restarted from zero: it holds at most this tick's increment
    e = int(r["e_q9_6"][0])
    assert int(r["integ_q12_19"][0]) in (0, (e * C["CK_KI_Q0_15"] + 2) >> 2)


def test_refused_commit_keeps_the_old_curve(fw):
    old = fw.sp_table()
    bad = table()
    bad[64] = bad[63] - 5
    assert P.parse_replies(exchange(fw, P.encode_table_load(bad, check=False)))[-1].reason == P.NAK_TABLE_NOT_MONOTONE
    for _ in range(3):
        r = decode_records(fw.step(*OP))
        assert not int(r["flags"][0]) & P.FLAG_CURVE_SWAPPED
    assert fw.sp_table() == old


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.binary(max_size=40), st.integers(0, 1023), st.integers(0, 1023),
                          st.integers(0, 1023)), min_size=1, max_size=40))
def test_random_bytes_give_only_well_formed_replies(fw, ticks):
    fw.init()
    for host, a0, a1, a2 in ticks:
        # sprinkle valid frames so the parser also sees good ones after bad ones
        rec = fw.step(a0, a1, a2, host + P.encode_read_table_entry(a0 % 70))
        v = decode_records(rec)
        reps = P.parse_replies(v.replies)  # raises on a malformed reply
        assert all(r.cmd == P.NAK or r.cmd & P.ACK_BIT for r in reps)
        assert 0 <= int(v["dac"][0]) <= 4095
        assert len(v.replies) <= P.TXQ_SIZE
