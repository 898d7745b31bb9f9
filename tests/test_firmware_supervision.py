"""Sensor supervision (issue 7): range and frozen-code checks, the safe output, the report.

Each case runs the C firmware (host build through ctypes) and the numba model side by
side on the same codes; both must agree byte for byte and with the specification in
docs/datapath.md (limits from ref.datapath_constants, bits from golden.protocol).
"""

from __future__ import annotations

import pytest

from golden import protocol as P
from golden.vectors import decode_records
from ref.datapath_constants import build_constants
from tests.conftest import require_tool

C = build_constants().as_dict()
OK = (400, 300, 500)  # plausible codes on all three channels (about 95 mmHg, 64 mmHg, 0 mm)
STUCK = C["CK_STUCK_TICKS"]


class Pair:
    """The C firmware and the model, fed the same bytes and codes."""

    def __init__(self, enabled: bool = True) -> None:
        require_tool("gcc")
        from golden.build import Firmware
        from verify.model_runtime import new_model

        self.fw, self.m = Firmware(), new_model()
        self.t = 0
        if enabled:
            self.send(P.encode_set_enable(1))

    def send(self, data: bytes) -> None:
        self.fw.send(data)
        self.m.rx(data)

    def step(self, a0: int, a1: int, a2: int) -> dict:
        """One tick; live pressures unless a code is given exactly (callers pass what they mean)."""
        rec = self.fw.step(a0, a1, a2)
        self.m.tick(a0, a1, a2)
        v = decode_records(rec)
        got = {k: int(c[0]) for k, c in v.columns.items()}
        for name in ("dac", "flags", "integ_q12_19", "v_set_q9_6"):
            assert self.m.get(name) == got[name], (name, self.t, (a0, a1, a2))
        got["fault"] = self.fw.field("fault")
        assert self.m.get("fault") == got["fault"], ("fault", self.t)
        self.fw.pop_replies(), self.m.pop_replies()
        self.t += 1
        return got

    def live(self, n: int, a: tuple[int, int, int] = OK) -> dict:
        """n ticks with the pressures alternating by one LSB (as noise makes them)."""
        r = {}
        for i in range(n):
            r = self.step(a[0] + (i & 1), a[1] + (i & 1), a[2])
        return r


LIMITS = {  # channel: (lowest plausible code, highest plausible code, range bit)
    0: (C["CK_P_CODE_MIN"], C["CK_P_CODE_MAX"], P.FAULT_RANGE_FLUID),
    1: (C["CK_P_CODE_MIN"], C["CK_P_CODE_MAX"], P.FAULT_RANGE_AIR),
    2: (C["CK_DEFL_CODE_MIN"], C["CK_DEFL_CODE_MAX"], P.FAULT_RANGE_DEFL),
}


@pytest.mark.parametrize("ch", [0, 1, 2])
def test_range_limits_are_exact_and_act_in_the_same_tick(ch):
    lo, hi, bit = LIMITS[ch]
    pair = Pair()
    pair.live(20)
    for code, faulted in ((lo, False), (hi, False), (lo - 1, True), (hi + 1, True), (0, True), (1023, True)):
        a = list(OK)
        a[ch] = code
        if ch != 0:
            a[0] += pair.t & 1  # keep the fluid pressure alive
        before = pair.m.get("integ_q12_19")
        r = pair.step(*a)
        assert bool(r["fault"] & bit) is faulted, (ch, code)
        assert bool(r["flags"] & P.FLAG_SENSOR_FAULT) is faulted
        if faulted:
            # air channel blind: vent; fluid or deflection unknown: closed centre; integrator held
            want = C["CK_VENT_CODE"] if ch == 1 else C["CK_CENTRE_CODE"]
            assert r["dac"] == want and r["integ_q12_19"] == before
        pair.live(3)


@pytest.mark.parametrize("ch", [0, 1])
def test_a_frozen_pressure_is_reported_after_exactly_the_stuck_time_and_clears_at_once(ch):
    pair = Pair()
    pair.live(10)
    a = list(OK)
    a[ch] += 7  # a new code: the counter starts from 0 here
    for i in range(STUCK):
        if ch == 1:
            a[0] = OK[0] + (i & 1)
        else:
            a[1] = OK[1] + (i & 1)
        r = pair.step(*a)
        assert r["fault"] == 0, i
    r = pair.step(*a)
    assert r["fault"] == (P.FAULT_STUCK_FLUID, P.FAULT_STUCK_AIR)[ch]
    assert r["dac"] == (C["CK_CENTRE_CODE"], C["CK_VENT_CODE"])[ch]
    a[ch] += 1
    assert pair.step(*a)["fault"] == 0  # the code moved: healthy again in the same tick


def test_a_still_membrane_is_not_a_frozen_laser_but_a_moving_set_point_makes_it_one():
    pair = Pair()
    anchor = pair.step(*OK)["v_set_q9_6"]  # the deflection code changes here (from 0): the anchor
    # the set point barely moves (fluid alternates by one code): the deflection may hold its code
    r = pair.live(4 * STUCK)
    assert r["fault"] == 0
    # the fluid pressure ramps, so the set point moves; the deflection code stays: frozen from the
    # first tick the set point is CK_STUCK_DV_Q9_6 away from the anchor (the code has long been unchanged)
    first, want = None, None
    for i in range(3 * STUCK):
        r = pair.step(OK[0] + i // 2, OK[1] + (i & 1), OK[2])
        if want is None and abs(r["v_set_q9_6"] - anchor) >= C["CK_STUCK_DV_Q9_6"]:
            want = i
        if r["fault"] and first is None:
            first = i
    assert want is not None and first == want
    assert r["fault"] == P.FAULT_STUCK_DEFL and r["dac"] == C["CK_CENTRE_CODE"]
    # the laser moves again: healthy at once
    assert pair.step(OK[0], OK[1], OK[2] + 1)["fault"] == 0


def test_disabled_still_reports_and_read_state_carries_the_fault_byte():
    pair = Pair(enabled=False)
    pair.live(5)
    r = pair.step(0, OK[1], OK[2])
    assert r["dac"] == C["CK_CENTRE_CODE"] and r["flags"] & P.FLAG_SENSOR_FAULT and not r["flags"] & P.FLAG_ENABLED
    pair.fw.send(P.encode_read_state())
    st = P.parse_replies(pair.fw.pop_replies())[0].state()
    assert st["fault"] == P.FAULT_RANGE_FLUID and st["flags"] & P.FLAG_SENSOR_FAULT
    assert st["version"] == P.PROTOCOL_VERSION == 2


def test_over_pressure_with_a_deflection_fault_still_vents():
    pair = Pair()
    pair.live(5)
    lim_code = next(c for c in range(1024) if (c * C["CK_P_GAIN"] + C["CK_P_OFFSET"]) >> 16 >= C["CK_P_AIR_LIMIT_Q9_6"])
    r = pair.step(OK[0], lim_code, 1023)
    assert r["flags"] & P.FLAG_OVERPRESSURE and r["fault"] == P.FAULT_RANGE_DEFL
    assert r["dac"] == C["CK_VENT_CODE"]  # venting wins over the closed centre
