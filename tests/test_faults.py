"""Faults in the closed loop (issue 7): short runs of a few faults, checked directly on the traces, and the
property evaluator checked on traces built to break a property."""

from __future__ import annotations

import numpy as np
import pytest

from golden import protocol as P
from verify import faults as F

T_END = 6.0  # fault 3..5 s, one second of recovery


@pytest.fixture(scope="module")
def base() -> F.Trace:
    return F.run_scenario(None, seed=2, t_end_s=T_END)


def _fault(name: str) -> F.Fault:
    return next(f for f in F.FAULTS if f.name == name)


def test_deflection_rail_high_is_reported_and_holds_the_closed_centre(base):
    f = _fault("open circuit, deflection, rail high")
    tr = F.run_scenario(f, seed=2, t_end_s=T_END)
    k_on, k_off = int(F.T_ON_s / F.TICK_s), int(F.T_OFF_s / F.TICK_s)
    assert (tr.adc_seen[k_on:k_off, 2] == 1023).all() and (tr.adc_seen[:k_on] == base.adc_seen[:k_on]).all()
    c = F.constants()
    w = slice(k_on, k_off)
    # from the first faulted tick: SENSOR_FAULT with RANGE_DEFL, the valve at closed centre, integrator held
    assert ((tr.flags[w] & P.FLAG_SENSOR_FAULT) != 0).all() and ((tr.fault[w] & P.FAULT_RANGE_DEFL) != 0).all()
    assert (tr.dac[w] == c["CK_CENTRE_CODE"]).all()
    assert (tr.integ_q12_19[w] == tr.integ_q12_19[k_on - 1]).all()
    assert not (tr.flags[:k_on] & P.FLAG_SENSOR_FAULT).any() and not (base.flags & P.FLAG_SENSOR_FAULT).any()
    # healthy again at the clear: the flag goes with the fault, and the PI runs on
    assert not (tr.flags[k_off:] & P.FLAG_SENSOR_FAULT).any() and tr.dac[k_off] != c["CK_CENTRE_CODE"]
    res = {o.prop: o for o in F.evaluate(f, tr, base)}
    assert res["P5 fault report"].kept is True and "0 ms after onset" in res["P5 fault report"].figures
    assert res["P3 region"].kept is True and res["P4 no windup"].kept is True


def test_frozen_pressure_is_reported_after_the_stuck_time(base):
    f = _fault("stuck fluid-pressure sensor")
    tr = F.run_scenario(f, seed=2, t_end_s=T_END)
    k_on = int(F.T_ON_s / F.TICK_s)
    first = int(np.flatnonzero(tr.flags & P.FLAG_SENSOR_FAULT)[0])
    # frozen from tick k_on: unchanged for CK_STUCK_TICKS ticks after it, then STUCK_FLUID
    assert first == k_on + F.constants()["CK_STUCK_TICKS"] and tr.fault[first] == P.FAULT_STUCK_FLUID


def test_blind_air_sensor_vents_a_real_over_pressure(base):
    f = _fault("air sensor open (rail low) during over-pressure")
    tr = F.run_scenario(f, seed=2, t_end_s=T_END)
    k_on, k_off = int(F.T_ON_s / F.TICK_s), int(F.T_OFF_s / F.TICK_s)
    c = F.constants()
    assert (tr.adc_seen[k_on:k_off, 1] == 0).all()
    assert (tr.dac[k_on:k_off] == c["CK_VENT_CODE"]).all()  # vented the whole time the watch is blind
    assert ((tr.fault[k_on:k_off] & P.FAULT_RANGE_AIR) != 0).all()
    res = {o.prop: o for o in F.evaluate(f, tr, base)}
    assert res["P1 vent"].kept is True and "worst vent latency 0 ticks" in res["P1 vent"].figures


def test_half_frame_changes_nothing_and_times_out(base):
    f = _fault("host link dropped mid-frame")
    tr = F.run_scenario(f, seed=2, t_end_s=T_END)
    ref = F.run_scenario(None, seed=2, t_end_s=T_END, baseline_of=f)
    assert np.array_equal(tr.dac, ref.dac) and np.array_equal(tr.integ_q12_19, ref.integ_q12_19)
    k_on = int(F.T_ON_s / F.TICK_s)
    timeout = F.constants()["CK_RX_TIMEOUT_TICKS"]
    naks = [(k, r.reason) for k in range(len(tr.replies)) for r in P.parse_replies(tr.replies[k]) if r.is_nak]
    # The partial frame's start byte arrives before tick k_on; it is dropped at the tick its age reaches
    # the timeout, with one NAK TIMEOUT and nothing else.
    assert naks == [(k_on + timeout - 1, P.NAK_TIMEOUT)]
    res = {o.prop: o for o in F.evaluate(f, tr, ref)}
    assert res["P6 half frame"].kept is True


def test_supply_lost_keeps_output_bounded(base):
    f = _fault("supply pressure lost")
    tr = F.run_scenario(f, seed=2, t_end_s=T_END)
    assert not np.array_equal(tr.v_true_mL, base.v_true_mL)  # the fault did act on the plant
    c = F.constants()
    assert tr.dac.min() >= 0 and tr.dac.max() <= c["CK_DAC_MAX"]
    assert np.abs(tr.integ_q12_19).max() <= c["CK_INTEG_MAX_Q12_19"]


def _synthetic(n: int = 3000) -> F.Trace:
    c = F.constants()
    return F.Trace(t_s=np.arange(n) * F.TICK_s, adc_seen=np.zeros((n, 3), np.int64),
                   dac=np.full(n, c["CK_CENTRE_CODE"]), flags=np.full(n, P.FLAG_ENABLED),
                   integ_q12_19=np.zeros(n, np.int64), p_air_q9_6=np.full(n, 6400), e_q9_6=np.zeros(n, np.int64),
                   fault=np.zeros(n, np.int64), v_true_mL=np.full(n, 150.0), p_air_true_mmHg=np.full(n, 100.0), replies=[b""] * n)


def test_evaluator_flags_a_missed_vent_and_windup():
    base = _synthetic()
    tr = _synthetic()
    c = F.constants()
    k = int(F.T_ON_s / F.TICK_s) + 10
    tr.p_air_q9_6[k] = c["CK_P_AIR_LIMIT_Q9_6"]  # measured at the limit, DAC not vent: P1 broken
    tr.p_air_true_mmHg[k] = 300.0
    tr.integ_q12_19[int(F.T_OFF_s / F.TICK_s) - 1] = 500 << 19  # 500 codes above baseline: windup
    tr.e_q9_6[int(F.T_OFF_s / F.TICK_s):] = int(64 * 3 * F.RECOVERY_BAND_mL)  # never tracks again
    res = {o.prop: o for o in F.evaluate(_fault("stuck deflection sensor"), tr, base)}
    assert res["P1 vent"].kept is False and "1 of them not vented" in res["P1 vent"].figures
    assert res["P4 no windup"].kept is False and "+500" in res["P4 no windup"].figures
    assert res["P7 recovery"].kept is False
    assert res["P5 fault report"].kept is False and "never reported" in res["P5 fault report"].figures
    ok = {o.prop: o for o in F.evaluate(_fault("stuck deflection sensor"), base, base)}
    assert ok["P1 vent"].kept is None and ok["P4 no windup"].kept is True and ok["P7 recovery"].kept is True


def test_every_fault_has_every_property_row():
    assert len(F.FAULTS) >= 10
    kinds = {f.kind for f in F.FAULTS}
    assert {"sensor", "plant", "link"} <= kinds
    base = _synthetic()
    for f in F.FAULTS:
        props = [o.prop for o in F.evaluate(f, base, base)]
        assert sorted(props) == sorted(F.PROPERTIES), f.name


def test_model_in_the_loop_is_the_c_firmware_in_the_loop():
    # The fault runs use the numba model; the same fault with the C firmware gives the same loop.
    from tests.conftest import require_tool

    require_tool("gcc")
    f = _fault("open circuit, fluid, rail low")
    m = F.run_scenario(f, seed=3, t_end_s=4.0)
    c = F.run_scenario(f, seed=3, t_end_s=4.0, controller="c")
    assert np.array_equal(m.dac, c.dac) and np.array_equal(m.flags, c.flags)
    assert np.array_equal(m.integ_q12_19, c.integ_q12_19) and m.replies == c.replies
    assert np.array_equal(m.fault, c.fault) and (m.fault != 0).any()
    assert np.array_equal(m.v_true_mL, c.v_true_mL)
