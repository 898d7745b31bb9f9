"""The host link's frame format in Python: identifiers, encoder, reply decoder.

Holds the ONE definition of the protocol's numbers (start byte, command codes,
NAK reason codes, queue sizes, status flag bits); ``golden.header`` renders
them into ``ck_params.h`` so the firmware and this module can never disagree.
Builds request frames (stimuli, the panel, the model's tests) and parses the
firmware's reply bytes. Documented in ``golden/firmware/PROTOCOL.md``.

Never: talks to a port or a file, or computes datapath values (those are in
``ref.datapath_constants``).

Frame: ``SOF LEN CMD payload[LEN] CRC``; SOF = 0xA5, LEN = payload bytes,
CRC = CRC-8 (poly 0x07, init 0, no reflection, no final xor) over LEN, CMD and
the payload; multi-byte fields little-endian.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Iterable, Sequence

from ref.errors import KitError

SOF = 0xA5
MAX_PAYLOAD = 8  # longest request payload the firmware accepts (LEN above -> BAD_LENGTH)
TXQ_SIZE = 128  # firmware reply queue, bytes
PROTOCOL_VERSION = 2  # 2: flags widened to u16 (SENSOR_FAULT), fault byte in READ_STATE

# Requests (host -> firmware). A reply to request CMD carries CMD | ACK_BIT.
CMD_SET_CURVE = 0x01  # u16 slope_q4_12, i16 intercept_q9_6
CMD_SET_ENABLE = 0x02  # u8 0/1
CMD_SET_INTEGRATOR = 0x03  # i32 integ_q12_19
CMD_READ_STATE = 0x04  # -
CMD_TABLE_BEGIN = 0x10  # -
CMD_TABLE_ENTRY = 0x11  # u8 index, i16 v_q9_6
CMD_TABLE_COMMIT = 0x12  # -
CMD_TABLE_ABORT = 0x13  # -
CMD_READ_TABLE_ENTRY = 0x14  # u8 index
ACK_BIT = 0x80
NAK = 0xFF  # reply: u8 cmd (0 when not yet known), u8 reason

REQUEST_LEN = {CMD_SET_CURVE: 4, CMD_SET_ENABLE: 1, CMD_SET_INTEGRATOR: 4, CMD_READ_STATE: 0,
               CMD_TABLE_BEGIN: 0, CMD_TABLE_ENTRY: 3, CMD_TABLE_COMMIT: 0, CMD_TABLE_ABORT: 0,
               CMD_READ_TABLE_ENTRY: 1}
COMMAND_NAMES = {CMD_SET_CURVE: "SET_CURVE", CMD_SET_ENABLE: "SET_ENABLE", CMD_SET_INTEGRATOR: "SET_INTEGRATOR",
                 CMD_READ_STATE: "READ_STATE", CMD_TABLE_BEGIN: "TABLE_BEGIN", CMD_TABLE_ENTRY: "TABLE_ENTRY",
                 CMD_TABLE_COMMIT: "TABLE_COMMIT", CMD_TABLE_ABORT: "TABLE_ABORT",
                 CMD_READ_TABLE_ENTRY: "READ_TABLE_ENTRY"}

# NAK reasons.
NAK_BAD_CRC = 1
NAK_BAD_LENGTH = 2
NAK_UNKNOWN_CMD = 3
NAK_OUT_OF_RANGE = 4
NAK_SEQUENCE = 5
NAK_TABLE_INCOMPLETE = 6
NAK_TABLE_NOT_MONOTONE = 7
NAK_TIMEOUT = 8
NAK_OVERFLOW = 9
REASON_NAMES = {NAK_BAD_CRC: "bad CRC", NAK_BAD_LENGTH: "bad length", NAK_UNKNOWN_CMD: "unknown command",
                NAK_OUT_OF_RANGE: "out of range", NAK_SEQUENCE: "sequence error",
                NAK_TABLE_INCOMPLETE: "table incomplete", NAK_TABLE_NOT_MONOTONE: "table not monotone",
                NAK_TIMEOUT: "timeout", NAK_OVERFLOW: "overflow"}

# Status flags word, u16 (vector field `flags`, READ_STATE field `flags`): state after the tick.
FLAG_ENABLED = 0x01  # controller enabled
FLAG_OVERPRESSURE = 0x02  # p_air >= limit this tick (vents when enabled)
FLAG_SAT_HIGH = 0x04  # output clamped to CK_DAC_MAX this tick
FLAG_SAT_LOW = 0x08  # output clamped to 0 this tick
FLAG_WINDUP_HOLD = 0x10  # anti-windup held the integrator this tick
FLAG_INTEG_LIMIT = 0x20  # integrator clamped to +-CK_INTEG_MAX this tick
FLAG_CURVE_SWAPPED = 0x40  # a new curve took effect at the start of this tick
FLAG_TABLE_LOADING = 0x80  # a table load is open (TABLE_BEGIN seen, no COMMIT/ABORT yet)
FLAG_SENSOR_FAULT = 0x100  # a sensor is faulted this tick (detail: READ_STATE `fault`); safe output
FLAG_NAMES = {FLAG_ENABLED: "ENABLED", FLAG_OVERPRESSURE: "OVERPRESSURE", FLAG_SAT_HIGH: "SAT_HIGH",
              FLAG_SAT_LOW: "SAT_LOW", FLAG_WINDUP_HOLD: "WINDUP_HOLD", FLAG_INTEG_LIMIT: "INTEG_LIMIT",
              FLAG_CURVE_SWAPPED: "CURVE_SWAPPED", FLAG_TABLE_LOADING: "TABLE_LOADING",
              FLAG_SENSOR_FAULT: "SENSOR_FAULT"}

# Sensor fault byte (state `fault`, READ_STATE field `fault`): which channel, which check, this tick.
FAULT_RANGE_FLUID = 0x01  # AN0 outside CK_P_CODE_MIN..CK_P_CODE_MAX (open circuit, failed transducer)
FAULT_RANGE_AIR = 0x02  # AN1 outside CK_P_CODE_MIN..CK_P_CODE_MAX
FAULT_RANGE_DEFL = 0x04  # AN2 outside CK_DEFL_CODE_MIN..CK_DEFL_CODE_MAX (laser at its range end)
FAULT_STUCK_FLUID = 0x08  # AN0 unchanged for CK_STUCK_TICKS
FAULT_STUCK_AIR = 0x10  # AN1 unchanged for CK_STUCK_TICKS
FAULT_STUCK_DEFL = 0x20  # AN2 unchanged for CK_STUCK_TICKS while the set point moved CK_STUCK_DV
FAULT_NAMES = {FAULT_RANGE_FLUID: "RANGE_FLUID", FAULT_RANGE_AIR: "RANGE_AIR", FAULT_RANGE_DEFL: "RANGE_DEFL",
               FAULT_STUCK_FLUID: "STUCK_FLUID", FAULT_STUCK_AIR: "STUCK_AIR", FAULT_STUCK_DEFL: "STUCK_DEFL"}
FAULT_AIR = FAULT_RANGE_AIR | FAULT_STUCK_AIR  # the over-pressure watch is blind: vent

# READ_STATE reply payload, little-endian (see PROTOCOL.md).
STATE_FIELDS = ("tick", "dac", "integ_q12_19", "v_q9_6", "v_set_q9_6", "e_q9_6", "p_fluid_q9_6", "p_air_q9_6",
                "flags", "fault", "load_count", "tx_lost", "curve_kind", "slope_q4_12", "intercept_q9_6",
                "version")
STATE_STRUCT = struct.Struct("<HHihhhhhHBBBBHhB")
STATE_LEN = STATE_STRUCT.size
NAK_FRAME_LEN = 2 + 4  # SOF LEN CMD + payload 2 + CRC
CURVE_LINEAR = 0
CURVE_TABLE = 1


def crc8(data: bytes | Iterable[int]) -> int:
    """CRC-8, polynomial x^8+x^2+x+1 (0x07), init 0, MSB first, no final xor (CRC-8/SMBUS)."""
    crc = 0
    for b in bytes(data):
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def frame(cmd: int, payload: bytes = b"") -> bytes:
    """One frame: SOF LEN CMD payload CRC (no range checks: stimuli build bad frames on purpose)."""
    if not 0 <= cmd <= 255 or len(payload) > 255:
        raise KitError("frame does not fit the format", field="cmd/payload", value=(cmd, len(payload)))
    body = bytes([len(payload), cmd]) + payload
    return bytes([SOF]) + body + bytes([crc8(body)])


def _datapath() -> dict[str, int]:
    from ref.datapath_constants import build_constants

    return build_constants().as_dict()


def slope_to_q4_12(slope_mL_per_mmHg: float) -> int:
    """Nearest Q4.12 code of a slope (Python round: half to even, as ref.setpoint_curves)."""
    return int(round(slope_mL_per_mmHg * 4096.0))


def mL_to_q9_6(v_mL: float) -> int:
    return int(round(v_mL * 64.0))


def encode_set_curve(slope: float | int, intercept: float | int, *, q: bool = False, check: bool = True) -> bytes:
    """SET_CURVE. ``q=False``: physical mL/mmHg and mL; ``q=True``: raw slope_q4_12 and intercept_q9_6."""
    s_q = int(slope) if q else slope_to_q4_12(float(slope))
    i_q = int(intercept) if q else mL_to_q9_6(float(intercept))
    if check:
        c = _datapath()
        if not 0 <= s_q <= c["CK_SLOPE_MAX_Q4_12"]:
            raise KitError(f"slope outside 0..{c['CK_SLOPE_MAX_Q4_12']} (Q4.12)", field="slope_q4_12", value=s_q)
        if not c["CK_INTERCEPT_MIN_Q9_6"] <= i_q <= c["CK_INTERCEPT_MAX_Q9_6"]:
            raise KitError("intercept outside the host range", field="intercept_q9_6", value=i_q)
    return frame(CMD_SET_CURVE, struct.pack("<Hh", s_q & 0xFFFF, _s16(i_q)))


def _s16(x: int) -> int:
    return ((int(x) + 0x8000) & 0xFFFF) - 0x8000


def _s32(x: int) -> int:
    return ((int(x) + 0x80000000) & 0xFFFFFFFF) - 0x80000000


def encode_set_enable(on: bool | int) -> bytes:
    return frame(CMD_SET_ENABLE, bytes([int(on) & 0xFF]))


def encode_set_integrator(integ_q12_19: int) -> bytes:
    return frame(CMD_SET_INTEGRATOR, struct.pack("<i", _s32(integ_q12_19)))


def encode_read_state() -> bytes:
    return frame(CMD_READ_STATE)


def encode_table_begin() -> bytes:
    return frame(CMD_TABLE_BEGIN)


def encode_table_entry(index: int, v_q9_6: int) -> bytes:
    return frame(CMD_TABLE_ENTRY, struct.pack("<Bh", index & 0xFF, _s16(v_q9_6)))


def encode_table_commit() -> bytes:
    return frame(CMD_TABLE_COMMIT)


def encode_table_abort() -> bytes:
    return frame(CMD_TABLE_ABORT)


def encode_read_table_entry(index: int) -> bytes:
    return frame(CMD_READ_TABLE_ENTRY, bytes([index & 0xFF]))


def check_table(entries_q9_6: Sequence[int], source: str = "curve table") -> list[int]:
    """A table the firmware would commit: 65 entries, each in 50..300 mL, non-decreasing; else KitError naming the entry."""
    c = _datapath()
    n, lo, hi = c["CK_SP_TABLE_LEN"], c["CK_V_SET_MIN_Q9_6"], c["CK_V_SET_MAX_Q9_6"]
    vals = [int(v) for v in entries_q9_6]
    if len(vals) != n:
        raise KitError(f"a table has exactly {n} entries", file=source, field="entries", value=len(vals))
    for j, v in enumerate(vals):
        if not lo <= v <= hi:
            raise KitError(f"entry outside the operating region {lo / 64:g}..{hi / 64:g} mL (Q9.6 {lo}..{hi})",
                           file=source, field=f"entry[{j}]", value=v)
        if j and v < vals[j - 1]:
            raise KitError(f"table not monotone: entry {j} ({v}) below entry {j - 1} ({vals[j - 1]})",
                           file=source, field=f"entry[{j}]", value=v)
    return vals


def encode_table_load(entries_q9_6: Sequence[int], *, commit: bool = True, check: bool = True) -> list[bytes]:
    """TABLE_BEGIN, one TABLE_ENTRY per entry in order, TABLE_COMMIT: the frames, one per list item."""
    vals = check_table(entries_q9_6) if check else [int(v) for v in entries_q9_6]
    frames = [encode_table_begin()] + [encode_table_entry(j, v) for j, v in enumerate(vals)]
    if commit:
        frames.append(encode_table_commit())
    return frames


@dataclass(frozen=True)
class Reply:
    """One reply frame from the firmware."""

    cmd: int  # reply code: request | ACK_BIT, or NAK
    payload: bytes

    @property
    def is_nak(self) -> bool:
        return self.cmd == NAK

    @property
    def request(self) -> int:
        return self.payload[0] if self.is_nak else self.cmd & ~ACK_BIT & 0xFF

    @property
    def reason(self) -> int | None:
        return self.payload[1] if self.is_nak else None

    def state(self) -> dict[str, int]:
        if self.cmd != (CMD_READ_STATE | ACK_BIT) or len(self.payload) != STATE_LEN:
            raise KitError("not a READ_STATE reply", field="cmd", value=self.cmd)
        return dict(zip(STATE_FIELDS, STATE_STRUCT.unpack(self.payload)))

    def describe(self) -> str:
        name = COMMAND_NAMES.get(self.request, f"0x{self.request:02x}")
        if self.is_nak:
            return f"NAK {name}: {REASON_NAMES.get(self.reason or 0, self.reason)}"
        return f"ACK {name} {self.payload.hex()}"


def parse_replies(data: bytes, source: str = "reply bytes") -> list[Reply]:
    """Split the firmware's reply bytes into frames; KitError (naming the offset) on anything malformed.

    The firmware only ever emits whole, correct frames, so unlike the firmware's
    own parser this one does not resynchronise: any defect is an error.
    """
    out: list[Reply] = []
    i, n = 0, len(data)
    while i < n:
        if data[i] != SOF:
            raise KitError("expected start byte 0xA5", file=source, field=f"byte[{i}]", value=data[i])
        if i + 3 > n:
            raise KitError("truncated reply header", file=source, field=f"byte[{i}]", value=n - i)
        ln = data[i + 1]
        end = i + 3 + ln
        if end >= n:
            raise KitError("truncated reply frame", file=source, field=f"byte[{i}]", value=n - i)
        body = data[i + 1:end]
        if crc8(body) != data[end]:
            raise KitError("reply CRC mismatch", file=source, field=f"byte[{end}]", value=data[end])
        out.append(Reply(cmd=data[i + 2], payload=bytes(data[i + 3:end])))
        i = end + 1
    return out


def ack(cmd: int, payload: bytes = b"") -> bytes:
    """The exact bytes of an ACK the firmware sends (for tests building expected replies)."""
    return frame(cmd | ACK_BIT, payload)


def nak(cmd: int, reason: int) -> bytes:
    return frame(NAK, bytes([cmd & 0xFF, reason]))


# Identifiers rendered into ck_params.h by golden.header (name, value, comment).
C_IDENTIFIERS: tuple[tuple[str, int, str], ...] = (
    ("CK_PROTOCOL_VERSION", PROTOCOL_VERSION, "protocol version (READ_STATE field)"),
    ("CK_SOF", SOF, "frame start byte"),
    ("CK_MAX_PAYLOAD", MAX_PAYLOAD, "longest request payload accepted"),
    ("CK_TXQ_SIZE", TXQ_SIZE, "reply queue bytes"),
    ("CK_STATE_LEN", STATE_LEN, "READ_STATE reply payload bytes"),
    ("CK_NAK_FRAME_LEN", NAK_FRAME_LEN, "bytes of one NAK frame"),
    ("CK_ACK_BIT", ACK_BIT, "reply code = request code | ACK_BIT"),
    ("CK_NAK", NAK, "reply code of a NAK"),
    *((f"CK_CMD_{COMMAND_NAMES[c]}", c, f"request, payload {REQUEST_LEN[c]} bytes") for c in sorted(COMMAND_NAMES)),
    *((f"CK_LEN_{COMMAND_NAMES[c]}", REQUEST_LEN[c], "request payload length") for c in sorted(COMMAND_NAMES)),
    *((f"CK_NAK_{REASON_NAMES[r].upper().replace(' ', '_')}", r, f"NAK reason: {REASON_NAMES[r]}")
      for r in sorted(REASON_NAMES)),
    *((f"CK_FLAG_{FLAG_NAMES[f]}", f, "status flag bit") for f in sorted(FLAG_NAMES)),
    *((f"CK_FAULT_{FAULT_NAMES[f]}", f, "sensor fault bit") for f in sorted(FAULT_NAMES)),
    ("CK_FAULT_AIR", FAULT_AIR, "sensor fault bits that blind the over-pressure watch (vent)"),
    ("CK_CURVE_LINEAR", CURVE_LINEAR, "curve_kind: filled from slope/intercept"),
    ("CK_CURVE_TABLE", CURVE_TABLE, "curve_kind: loaded table"),
)
