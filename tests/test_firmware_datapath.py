"""The firmware's tick through the host shared library, against independently derived values.

Expectations come from the float formulas of bench.md / docs/datapath.md
(with a stated tolerance) or are hand-computed from the formats; none are the
firmware's own output.
"""

from __future__ import annotations

import numpy as np
import pytest

from golden import protocol as P
from golden.vectors import decode_records
from ref.bench_params import BENCH
from ref.datapath_constants import build_constants, deflection_code_to_w_mm, fluid_code_to_p_mmHg
from tests.conftest import require_tool

C = build_constants().as_dict()
LSB = 1.0 / 64
CTL = BENCH.controller
CODES_PER_MV = 4096 / 5000.0


@pytest.fixture(scope="module")
def lib_path():
    require_tool("gcc")
    from golden.build import build_shared_lib

    return build_shared_lib()


@pytest.fixture
def fw(lib_path):
    from golden.build import Firmware

    return Firmware(lib_path)


def rec(fw, a0, a1, a2, host=b""):
    v = decode_records(fw.step(a0, a1, a2, host))
    out = {k: int(c[0]) for k, c in v.columns.items()}
    out["replies"] = v.replies
    return out


def code_for_p(p_mmHg: float) -> int:
    ch = BENCH.converters.fluid
    return int(np.floor(ch.to_volts(p_mmHg) / 5.0 * 1024))


def code_for_v(v_mL: float) -> int:
    from ref.membrane import deflection_from_volume_mm

    w = float(deflection_from_volume_mm(v_mL, BENCH.membrane))
    return int(np.floor((w + 50.8) / 101.6 * 1024))


# operating point: 100 mmHg, the default curve's set point (180 mL) within ~1 mL, air well below 5 psi
OP = (code_for_p(100.0), code_for_p(90.0), code_for_v(100.0 + 0.8 * 100.0))


def test_pressure_conversion_every_code(fw):
    codes = np.arange(1024)
    got = np.array([fw.lib.ck_code_to_p_q9_6(int(c)) for c in codes]) * LSB
    want = fluid_code_to_p_mmHg(codes)  # bench.md: middle of the code's bin, float
    # rounding to Q9.6 (half an LSB) plus the gain's representation error over 1023 codes
    assert np.max(np.abs(got - want)) <= 0.5 * LSB + 1e-5


def test_volume_lookup_every_code(fw):
    from ref.membrane import volume_coordinate_mL

    codes = np.arange(1024)
    got = np.array([rec(fw, 300, 300, int(c))["v_q9_6"] for c in codes]) * LSB
    fine = np.arange(0, 1025)
    v_fine = volume_coordinate_mL(deflection_code_to_w_mm(fine), BENCH.membrane)
    want = v_fine[:1024]
    # linear interpolation over 16-code segments: h^2/8 * max|V''| ; entry rounding, interpolation rounding
    curv = np.max(np.abs(np.diff(v_fine, 2)))
    tol = 16 ** 2 / 8 * curv + 1.0 * LSB + 1e-9
    assert np.max(np.abs(got - want)) <= tol
    # at the table's nodes the lookup is the rounded entry itself
    for j in range(0, 64):
        assert abs(got[16 * j] - v_fine[16 * j]) <= 0.5 * LSB + 1e-9


def test_default_curve_setpoint(fw):
    for code in range(0, 1024, 7):
        r = rec(fw, code, 300, 512)
        p = float(fluid_code_to_p_mmHg(code))
        want = min(max(100.0 + 0.8 * p, 50.0), 300.0)
        # a line sampled at the nodes and interpolated is exact up to: the node pressure's
        # rounding (slope * 1/2 LSB), the entry's and the interpolation's rounding (1/2 LSB
        # each), and the slope's representation (3277/4096 vs 0.8: 4e-5 mL per mmHg)
        assert abs(r["v_set_q9_6"] * LSB - want) <= (1.0 + 0.5 * 0.8) * LSB + 4e-5 * abs(p) + 1e-9, code
        assert r["e_q9_6"] == r["v_set_q9_6"] - r["v_q9_6"]


@pytest.mark.parametrize("slope, intercept", [(2.0, 100.0), (5.0, 0.0), (0.0, 300.0), (1.37, 12.5)])
def test_linear_curve_from_host(fw, slope, intercept):
    rec(fw, *OP, P.encode_set_curve(slope, intercept))
    for _ in range(C["CK_SP_TABLE_LEN"] // C["CK_SP_FILL_PER_TICK"]):
        rec(fw, *OP)
    s_q = round(slope * 4096) / 4096
    for code in range(0, 1024, 11):
        r = rec(fw, code, 300, 512)
        p = float(fluid_code_to_p_mmHg(code))
        want = min(max(intercept + s_q * p, 50.0), 300.0)
        # as for the default curve, the node pressure's rounding scales with the slope
        assert abs(r["v_set_q9_6"] * LSB - want) <= (1.0 + 0.5 * slope) * LSB + 1e-6 * abs(p) + 1e-9, code


def test_pi_against_float_formula(fw):
    """Unsaturated PI over 400 ticks: DAC and integrator follow the float parallel PI on the
    firmware's own error signal (tolerances: gains' rounding, the integrator's rounding per tick)."""
    fw.send(P.encode_set_enable(1))
    integ_mV = 0.0
    sum_abs_codes = 0.0
    rng = np.random.default_rng(3)
    kp_codes = CTL.kp_mV_per_mL * CODES_PER_MV
    ki_codes = CTL.ki_mV_per_mL_s * CTL.ts_s * CODES_PER_MV
    for t in range(400):
        a2 = OP[2] + int(rng.integers(-3, 4))
        r = rec(fw, OP[0] + (t & 1), OP[1] + (t & 1), a2)  # live pressures: a frozen code is a fault
        e = r["e_q9_6"] * LSB
        integ_mV += ki_codes * e / CODES_PER_MV
        sum_abs_codes += abs(ki_codes * e)
        u_codes = CTL.valve_centre_mV * CODES_PER_MV + kp_codes * e + integ_mV * CODES_PER_MV
        assert 0 < u_codes < 4095
        assert abs(r["dac"] - u_codes) <= 1.0 + 1e-3 * abs(e) + 0.01, t
        # per tick the increment is rounded to 2^-19 code; Ki*Ts = -1331/2^15 is 3.3e-4 off
        # its real value, relative, on every increment
        tol = (t + 1) * 2**-19 + 3.5e-4 * sum_abs_codes
        assert abs(r["integ_q12_19"] / 2**19 - integ_mV * CODES_PER_MV) <= tol


def test_disabled_is_closed_centre_and_holds_integrator(fw):
    rec(fw, *OP, P.encode_set_enable(1))
    for _ in range(50):
        r = rec(fw, *OP)
    held = r["integ_q12_19"]
    assert held != 0
    r = rec(fw, *OP, P.encode_set_enable(0))
    assert r["dac"] == round(CTL.valve_centre_mV * CODES_PER_MV) == C["CK_CENTRE_CODE"]
    assert r["integ_q12_19"] == held and not r["flags"] & P.FLAG_ENABLED
    for a in ((0, 0, 0), (1023, 0, 1023), (0, 1023, 0)):
        r = rec(fw, *a)
        assert r["dac"] == C["CK_CENTRE_CODE"] and r["integ_q12_19"] == held


def test_power_up_state(fw):
    r = rec(fw, *OP)
    assert r["dac"] == C["CK_CENTRE_CODE"] and r["integ_q12_19"] == 0 and r["flags"] == 0  # disabled (CHOICE)


def test_overpressure_vents_and_holds_same_tick(fw):
    limit_mmHg = CTL.p_air_limit_mmHg
    rec(fw, *OP, P.encode_set_enable(1))
    for _ in range(30):
        r = rec(fw, *OP)
    held = r["integ_q12_19"]
    vent_codes = []
    for code in range(900, 1024):
        r = rec(fw, OP[0], code, OP[2])
        if r["flags"] & P.FLAG_OVERPRESSURE:
            vent_codes.append(code)
            assert r["dac"] == CTL.vent_dac_code and r["integ_q12_19"] == held
        else:
            assert r["integ_q12_19"] != held or r["e_q9_6"] == 0
            held = r["integ_q12_19"]
    first = vent_codes[0]
    assert vent_codes == list(range(first, 1024))
    # the limit is rounded up: never vents below 5 psi (up to the Q9.6 rounding of the pressure)
    assert float(fluid_code_to_p_mmHg(first)) >= limit_mmHg - 0.5 * LSB
    assert float(fluid_code_to_p_mmHg(first - 1)) < limit_mmHg + 0.5 * LSB
    # released: the PI resumes from the held integrator
    r = rec(fw, *OP)
    assert not r["flags"] & P.FLAG_OVERPRESSURE and r["integ_q12_19"] != held


def test_saturation_and_antiwindup(fw):
    rec(fw, *OP, P.encode_set_enable(1))
    # v far below v_set: e ~ +250 mL, Kp < 0 -> output on the low rail; the integrator
    # may move only towards leaving saturation, so it must not fall while held
    prev = None
    # codes inside every sensor's plausible range, pressures alive by one LSB (a rail or a
    # frozen code is a sensor fault, which holds the closed centre instead)
    p_hi, p_lo = C["CK_P_CODE_MAX"] - 1, C["CK_P_CODE_MIN"]
    w_lo, w_hi = C["CK_DEFL_CODE_MIN"] + 1, C["CK_DEFL_CODE_MAX"] - 1
    for t in range(500):
        r = rec(fw, p_hi + (t & 1), OP[1] + (t & 1), w_lo)
        assert r["dac"] == 0 and r["flags"] & P.FLAG_SAT_LOW
        if prev is not None:
            assert r["integ_q12_19"] >= prev or not r["flags"] & P.FLAG_WINDUP_HOLD
        prev = r["integ_q12_19"]
    assert r["flags"] & P.FLAG_WINDUP_HOLD
    # the integrator stayed bounded by what a non-saturating output allows
    assert abs(prev) / 2**19 <= 4095
    for t in range(500):
        r = rec(fw, p_lo + (t & 1), OP[1] + (t & 1), w_hi)
        assert r["dac"] == 4095 and r["flags"] & P.FLAG_SAT_HIGH


def test_adc_codes_above_range_are_clamped(lib_path):
    from golden.build import Firmware

    a, b = Firmware(lib_path), Firmware(lib_path)
    for f in (a, b):
        f.step(*OP, P.encode_set_enable(1))
    for t in range(20):
        ra = a.step(1023, 1023, 1023)
        rb = b.step(4000, 1024 + t, 65535)
        assert ra == rb


def test_new_curve_resets_integrator_at_swap(fw):
    rec(fw, *OP, P.encode_set_enable(1))
    for _ in range(20):
        rec(fw, *OP)
    r = rec(fw, *OP, P.encode_set_curve(0.85, 100.0))
    n_fill = -(-C["CK_SP_TABLE_LEN"] // C["CK_SP_FILL_PER_TICK"])  # ticks to fill the staging table
    v_set_old = r["v_set_q9_6"]
    for k in range(1, n_fill - 1):
        r = rec(fw, *OP)
        assert not r["flags"] & P.FLAG_CURVE_SWAPPED and r["v_set_q9_6"] == v_set_old and r["integ_q12_19"] != 0
    r = rec(fw, *OP)  # tick n_fill - 1 after the one the frame preceded: fill completes, swap
    assert r["flags"] & P.FLAG_CURVE_SWAPPED
    p = float(fluid_code_to_p_mmHg(OP[0]))
    assert abs(r["v_set_q9_6"] * LSB - (100 + 0.85 * p)) < (1.0 + 0.5 * 0.85) * LSB + 1e-3
    assert not r["flags"] & (P.FLAG_WINDUP_HOLD | P.FLAG_SAT_LOW | P.FLAG_SAT_HIGH)
    # the integrator restarted from zero this tick: only this tick's increment is in it
    inc = (r["e_q9_6"] * C["CK_KI_Q0_15"] + 2) >> 2
    assert r["integ_q12_19"] == inc


def test_set_and_read_integrator(fw):
    x = -(1234 << 19) + 77
    # READ_STATE is answered as soon as its frame completes, so it shows the value written
    fw.send(P.encode_set_integrator(x) + P.encode_read_state())
    reps = P.parse_replies(fw.pop_replies())
    assert reps[0].cmd == P.CMD_SET_INTEGRATOR | P.ACK_BIT
    assert reps[1].state()["integ_q12_19"] == x
    r = rec(fw, *OP)  # disabled: held
    assert r["integ_q12_19"] == x
