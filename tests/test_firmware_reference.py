"""The firmware tick against a small pure-Python transcription of docs/datapath.md.

The reference below is written from the specification (steps 0-5, the
interpolation, the linear fill), not from the C: Python's ``>>`` is a floor
shift, which is what C's arithmetic shift of a negative value does on every
target. Random ADC streams with curve, enable and integrator commands must
give the same outputs tick for tick.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st

from golden import protocol as P
from golden.vectors import decode_records
from ref.datapath_constants import build_constants
from tests.conftest import require_tool

CONST = build_constants()
K = CONST.as_dict()
VOL = [int(v) for v in CONST.vol_table_q9_6]


def sat16(x: int) -> int:
    return max(-32768, min(32767, x))


def interp(t, c: int, s: int) -> int:
    j, f = c >> s, c & ((1 << s) - 1)
    return t[j] + (((t[j + 1] - t[j]) * f + (1 << (s - 1))) >> s)


def p_q9_6(code: int) -> int:
    return (code * K["CK_P_GAIN"] + K["CK_P_OFFSET"]) >> 16


def linear_table(slope_q4_12: int, intercept_q9_6: int) -> list[int]:
    s = K["CK_SP_TABLE_SHIFT"]
    return [sat16(intercept_q9_6 + ((slope_q4_12 * p_q9_6(j << s) + 2048) >> 12)) for j in range(K["CK_SP_TABLE_LEN"])]


class Reference:
    def __init__(self) -> None:
        self.table = linear_table(K["CK_DEFAULT_SLOPE_Q4_12"], K["CK_DEFAULT_INTERCEPT_Q9_6"])
        self.integ = 0
        self.enabled = K["CK_ENABLED_AT_INIT"]
        self.fill: tuple[int, list[int]] | None = None  # (ticks left, the curve being filled)
        self.last = [0, 0, 0]  # sensor supervision: each code at the last tick, ticks unchanged
        self.same = [0, 0, 0]
        self.anchor, self.moved = 0, False  # set point when the deflection code last changed

    def supervise(self, a: tuple[int, int, int], v_set: int) -> int:
        """docs/datapath.md, sensor supervision: range per channel, then frozen codes."""
        fault = 0
        for ch, (lo, hi) in enumerate(((K["CK_P_CODE_MIN"], K["CK_P_CODE_MAX"]),) * 2
                                      + ((K["CK_DEFL_CODE_MIN"], K["CK_DEFL_CODE_MAX"]),)):
            if not lo <= a[ch] <= hi:
                fault |= (P.FAULT_RANGE_FLUID, P.FAULT_RANGE_AIR, P.FAULT_RANGE_DEFL)[ch]
        if a[2] != self.last[2]:
            self.anchor, self.moved = v_set, False
        if abs(v_set - self.anchor) >= K["CK_STUCK_DV_Q9_6"]:
            self.moved = True
        for ch in range(3):
            self.same[ch] = 0 if a[ch] != self.last[ch] else min(self.same[ch] + 1, K["CK_STUCK_TICKS"])
            self.last[ch] = a[ch]
            if self.same[ch] >= K["CK_STUCK_TICKS"] and (ch < 2 or self.moved):
                fault |= (P.FAULT_STUCK_FLUID, P.FAULT_STUCK_AIR, P.FAULT_STUCK_DEFL)[ch]
        return fault

    def set_curve(self, slope_q4_12: int, intercept_q9_6: int) -> None:
        # filled CK_SP_FILL_PER_TICK entries per tick: complete (and swapped) after ceil(65/5) ticks
        self.fill = (-(-K["CK_SP_TABLE_LEN"] // K["CK_SP_FILL_PER_TICK"]), linear_table(slope_q4_12, intercept_q9_6))

    def tick(self, a0: int, a1: int, a2: int) -> dict:
        if self.fill is not None:  # step 0
            left, tab = self.fill
            self.fill = (left - 1, tab) if left > 1 else None
            if left == 1:
                self.table, self.integ = tab, 0
        p_fluid, p_air = p_q9_6(a0), p_q9_6(a1)  # step 1
        v = interp(VOL, a2, K["CK_VOL_TABLE_SHIFT"])  # step 2
        v_set = min(max(interp(self.table, a0, K["CK_SP_TABLE_SHIFT"]), K["CK_V_SET_MIN_Q9_6"]),
                    K["CK_V_SET_MAX_Q9_6"])  # step 3
        e = v_set - v  # step 4
        fault = self.supervise((a0, a1, a2), v_set)
        if not self.enabled:  # step 5
            dac = K["CK_CENTRE_CODE"]
        elif p_air >= K["CK_P_AIR_LIMIT_Q9_6"] or fault & P.FAULT_AIR:
            dac = K["CK_VENT_CODE"]
        elif fault:
            dac = K["CK_CENTRE_CODE"]
        else:
            p_term = e * K["CK_KP_Q8_7"]
            inc = (e * K["CK_KI_Q0_15"] + 2) >> K["CK_KI_SHIFT"]
            cand = self.integ + inc
            u_cand = K["CK_CENTRE_Q13"] + p_term + ((cand + 32) >> 6)
            if not ((u_cand > K["CK_U_MAX_Q13"] and inc > 0) or (u_cand < 0 and inc < 0)):
                self.integ = max(-K["CK_INTEG_MAX_Q12_19"], min(K["CK_INTEG_MAX_Q12_19"], cand))
            u = K["CK_CENTRE_Q13"] + p_term + ((self.integ + 32) >> 6)
            dac = max(0, min(K["CK_DAC_MAX"], (u + 4096) >> 13))
        return {"dac": dac, "integ_q12_19": self.integ, "v_q9_6": v, "v_set_q9_6": v_set, "e_q9_6": e,
                "p_fluid_q9_6": p_fluid, "p_air_q9_6": p_air}


_adc = st.integers(0, 1023)
_cmd = st.one_of(
    st.none(), st.none(), st.none(), st.none(), st.none(), st.none(),
    st.tuples(st.just("curve"), st.integers(0, K["CK_SLOPE_MAX_Q4_12"]), st.integers(0, K["CK_INTERCEPT_MAX_Q9_6"])),
    st.tuples(st.just("enable"), st.integers(0, 1)),
    st.tuples(st.just("integ"), st.integers(-K["CK_INTEG_MAX_Q12_19"], K["CK_INTEG_MAX_Q12_19"])),
)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(_adc, _adc, _adc, _cmd), min_size=1, max_size=120), st.integers(0, 1023))
def test_tick_matches_the_specification(ticks, walk_seed):
    require_tool("gcc")
    from golden.build import Firmware

    fw, ref = Firmware(), Reference()
    fw.send(P.encode_set_enable(1))
    ref.enabled = 1
    rng = np.random.default_rng(walk_seed)
    for a0, a1, a2, cmd in ticks:
        if rng.random() < 0.5:  # mostly near an operating point so the PI is not always saturated
            a0, a1, a2 = 400 + a0 % 40, 300 + a1 % 40, 480 + a2 % 60
        host = b""
        if cmd is not None:
            if cmd[0] == "curve":
                host = P.encode_set_curve(cmd[1], cmd[2], q=True)
                ref.set_curve(cmd[1], cmd[2])
            elif cmd[0] == "enable":
                host = P.encode_set_enable(cmd[1])
                ref.enabled = cmd[1]
            else:
                host = P.encode_set_integrator(cmd[1])
                ref.integ = cmd[1]
        got = decode_records(fw.step(a0, a1, a2, host))
        want = ref.tick(a0, a1, a2)
        for k, v in want.items():
            assert int(got[k][0]) == v, (k, a0, a1, a2, cmd)


def test_every_code_of_every_channel_matches_the_specification():
    require_tool("gcc")
    from golden.build import Firmware

    fw, ref = Firmware(), Reference()
    fw.send(P.encode_set_enable(1))
    ref.enabled = 1
    for ch in range(3):
        for code in range(1024):
            a = [410 + (code & 1), 300 + (code & 1), 500]  # live pressures: a frozen code is a fault
            a[ch] = code
            got = decode_records(fw.step(*a))
            want = ref.tick(*a)
            assert {k: int(got[k][0]) for k in want} == want, (ch, code)
