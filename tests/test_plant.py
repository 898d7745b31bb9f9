"""The nominal plant's pieces against hand-computed values and conservation laws."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ref.bench_params import BENCH, MMHG_PER_PSI, PA_PER_MMHG, PA_PER_PSI, R_AIR_J_PER_KG_K
from ref.plant import (NX, X_PA_Pa, X_SPOOL_mV, X_W_mm, air_mass_flow_kg_s, elastic_pressure_Pa,
                       fluid_pressure_Pa, gas_volume_m3, new_breaks, new_work, orifice_flow_m3s, vm_m3)
from ref.plant_params import nominal_aug, pack_plant
from ref.pump import pump_flow_m3s, schedule_pump_change
from ref.sensors import adc_code, dac_mV, to_volts
from ref.valve import iso6358_kg_s

PRM = pack_plant(BENCH)
AUG = nominal_aug()
K_RHO = 1.185 * math.sqrt(293.15 / 295.15)  # rho0 * sqrt(T0/T) = 1.18098 kg/m^3
PATM = 101325.0


# ---- ISO 6358 ---------------------------------------------------------------------
def test_iso6358_choked_is_linear_in_upstream_pressure():
    # p_dn/p_up = 50/300 = 0.167 <= b = 0.3: phi = 1, m = C p_up rho0 sqrt(T0/T) = 1e-8*3e5*1.18098
    assert iso6358_kg_s(3.0e5, 0.5e5, 1e-8, 0.3, K_RHO, 1 / 0.7) == pytest.approx(3.5429348e-3, rel=1e-7)


def test_iso6358_subcritical_by_hand():
    # r = 0.75, x = (0.75-0.3)/0.7 = 0.642857, phi = sqrt(1 - 0.413265) = 0.765986
    assert iso6358_kg_s(2.0e5, 1.5e5, 1e-8, 0.3, K_RHO, 1 / 0.7) == pytest.approx(1.80922586e-3, rel=1e-7)


def test_iso6358_reverses_sign_and_is_zero_without_difference():
    assert iso6358_kg_s(1.5e5, 2.0e5, 1e-8, 0.3, K_RHO, 1 / 0.7) == pytest.approx(-1.80922586e-3, rel=1e-7)
    assert iso6358_kg_s(1.2e5, 1.2e5, 1e-8, 0.3, K_RHO, 1 / 0.7) == 0.0


# ---- valve dead band, openings, relief ------------------------------------------------
@pytest.mark.parametrize("u", [2325.0, 2350.0, 2407.5, 2489.999, 2490.0])
def test_dead_band_gives_no_air_flow(u):
    for p_gauge_mmHg in (0.0, 80.0, 200.0):
        assert air_mass_flow_kg_s(PATM + p_gauge_mmHg * PA_PER_MMHG, u, PRM, AUG) == 0.0


def test_supply_flow_above_band_by_hand():
    pa = PATM + 100 * PA_PER_MMHG
    u = 2490.0 + 0.5 * (5000.0 - 2490.0)  # half open to supply
    p_sup = PATM + 25 * PA_PER_PSI
    r = pa / p_sup
    x = (r - 0.3) / 0.7
    expected = 1e-8 * 0.5 * p_sup * K_RHO * math.sqrt(1 - x * x)
    assert air_mass_flow_kg_s(pa, u, PRM, AUG) == pytest.approx(expected, rel=1e-12)


def test_exhaust_flow_below_band_by_hand():
    pa = PATM + 100 * PA_PER_MMHG
    u = 2325.0 * 0.25  # opening (2325 - u)/2325 = 0.75 to exhaust
    r = PATM / pa
    x = (r - 0.3) / 0.7
    expected = -1e-8 * 0.75 * pa * K_RHO * math.sqrt(1 - x * x)
    assert air_mass_flow_kg_s(pa, u, PRM, AUG) == pytest.approx(expected, rel=1e-12)


def test_relief_valve_opens_at_7_psi():
    closed = PATM + 6.99 * PA_PER_PSI
    assert air_mass_flow_kg_s(closed, 2407.5, PRM, AUG) == 0.0
    half = PATM + 7.25 * PA_PER_PSI  # CHOICE: full opening 0.5 psi above -> half open
    expected = -1e-8 * 0.5 * half * K_RHO * math.sqrt(1 - ((PATM / half - 0.3) / 0.7) ** 2)
    assert air_mass_flow_kg_s(half, 2407.5, PRM, AUG) == pytest.approx(expected, rel=1e-12)


# ---- orifice, membrane, force balance ---------------------------------------------------
def test_orifice_law_by_hand():
    a = 0.0228 * 0.0254**2
    dp = 100 * PA_PER_MMHG
    q = a * math.sqrt(2 * dp / 1100.0)  # from dp = rho/(2 A^2) Q^2
    assert orifice_flow_m3s(dp, PRM, AUG) == pytest.approx(q, rel=1e-12)
    assert orifice_flow_m3s(-dp, PRM, AUG) == pytest.approx(-q, rel=1e-12)


def test_force_balance_linear_spring():
    from ref.membrane import dVm_dw_mL_per_mm

    a0_m2 = float(dVm_dw_mL_per_mm(0.0)) * 1e-6 * 1e3
    k = 0.01 * 4.4482216152605 / 0.0254  # 0.01 lbf/in in N/m
    w = 20.0
    assert elastic_pressure_Pa(w, PRM, AUG) == pytest.approx(k * 0.020 / a0_m2, rel=1e-12)
    x = np.zeros(NX)
    x[X_W_mm], x[X_PA_Pa] = w, PATM + 1000.0
    assert fluid_pressure_Pa(x, PRM, AUG) == pytest.approx(1000.0 + k * 0.020 / a0_m2, rel=1e-12)


def test_membrane_polynomial_matches_membrane_model():
    from ref.membrane import swept_volume_mL

    for w in (-50.8, -10.0, 0.0, 13.3, 50.8):
        assert vm_m3(w, PRM) * 1e6 == pytest.approx(float(swept_volume_mL(w)), rel=1e-12, abs=1e-12)
    assert gas_volume_m3(0.0, PRM, AUG) == pytest.approx(500e-6)


# ---- pump ------------------------------------------------------------------------------
def test_pump_delivers_one_stroke_volume_per_beat():
    t = np.linspace(0.0, 1.2, 200001)
    q = np.array([pump_flow_m3s(x, PRM) for x in t])
    assert np.trapezoid(q, t) == pytest.approx(80e-6, rel=1e-6)
    assert q.max() == pytest.approx(math.pi * 80e-6 / (2 * 0.36), rel=1e-6)
    assert np.all(q[t >= 0.36 + 1e-9] == 0.0)


def test_pump_change_takes_over_at_the_next_beat_start():
    prm = PRM.copy()
    schedule_pump_change(0.5, prm, 1.0, 0.5, 60e-6)  # 60 bpm, 50 % systole, 60 mL
    assert pump_flow_m3s(1.1, prm) == 0.0  # still the old beat's diastole (1.2 s beat)
    assert pump_flow_m3s(1.2 + 0.25, prm) == pytest.approx(math.pi * 60e-6 / (2 * 0.5), rel=1e-12)
    assert pump_flow_m3s(1.2 + 0.75, prm) == 0.0


# ---- converters -------------------------------------------------------------------------
@pytest.mark.parametrize("volts, code", [(0.0, 0), (0.5, 102), (2.5, 512), (4.5, 921), (4.9999, 1023),
                                         (5.0, 1023), (-0.2, 0)])
def test_adc_codes_by_hand(volts, code):
    assert adc_code(volts, 5.0, 1024.0) == code


@pytest.mark.parametrize("code, mv", [(0, 0.0), (1, 1.220703125), (2048, 2500.0), (4095, 4998.779296875),
                                      (5000, 4998.779296875)])
def test_dac_by_hand(code, mv):
    assert dac_mV(code, 4096.0, 5000.0) == pytest.approx(mv, abs=1e-12)


def test_sensor_rails_and_scales():
    cv = BENCH.converters
    f = cv.fluid
    assert to_volts(0.0, f.phys_lo, f.volts_lo, f.volts_per_unit, 0.0, 5.0) == pytest.approx(0.5)
    assert to_volts(5 * MMHG_PER_PSI, f.phys_lo, f.volts_lo, f.volts_per_unit, 0.0, 5.0) == pytest.approx(4.5)
    assert to_volts(400.0, f.phys_lo, f.volts_lo, f.volts_per_unit, 0.0, 5.0) == 5.0  # saturates
    assert to_volts(-200.0, f.phys_lo, f.volts_lo, f.volts_per_unit, 0.0, 5.0) == 0.0
    d = cv.deflection
    assert to_volts(0.0, d.phys_lo, d.volts_lo, d.volts_per_unit, 0.0, 5.0) == pytest.approx(2.5)
    assert to_volts(60.0, d.phys_lo, d.volts_lo, d.volts_per_unit, 0.0, 5.0) == 5.0


# ---- conservation over a simulated run -----------------------------------------------------
def _open_loop(u_mV: float, n_ticks: int, x0: np.ndarray):
    from ref.plant import advance_tick
    from ref.closed_loop import N_LOG_COLS

    prm = PRM.copy()
    x = x0.copy()
    work, brk = new_work(), new_breaks()
    fs = 4096.0  # a fine "logger" to integrate the flows
    log_t = np.arange(int(n_ticks * 0.002 * fs)) / fs
    log_out = np.zeros((log_t.size, N_LOG_COLS))
    pos = np.zeros(1, dtype=np.int64)
    for k in range(n_ticks):
        advance_tick(k * 0.002, 0.002, 3, x, u_mV, prm, AUG, work, brk, log_t, pos, log_out)
    return x, log_t, log_out


def test_volume_balance_and_air_mass_conserved_with_valve_shut():
    from ref.plant import L_Q_IN_Lmin, L_Q_OUT_Lmin, L_V_mL
    from ref.closed_loop import settled_state

    x0 = settled_state(1.2, 100.0)
    x, t, lo = _open_loop(2407.5, 1200, x0)  # 2.4 s = two beats, valve in its dead band
    v = lo[:, L_V_mL]
    q = (lo[:, L_Q_IN_Lmin] - lo[:, L_Q_OUT_Lmin]) / 60.0 * 1000.0  # mL/s
    # dV/dt = Q_in - Q_out: the integrated flows equal the volume change (quadrature error << 0.01 mL)
    assert v[-1] - v[0] == pytest.approx(np.trapezoid(q, t), abs=0.01)
    # closed air chamber, isothermal: P_a * Va (the air mass) is constant
    m0 = x0[X_PA_Pa] * gas_volume_m3(x0[X_W_mm], PRM, AUG) / (R_AIR_J_PER_KG_K * 295.15)
    m1 = x[X_PA_Pa] * gas_volume_m3(x[X_W_mm], PRM, AUG) / (R_AIR_J_PER_KG_K * 295.15)
    assert m1 == pytest.approx(m0, rel=1e-9)
    assert x[X_SPOOL_mV] == pytest.approx(2407.5)


def test_air_mass_grows_by_the_integrated_valve_flow():
    from ref.closed_loop import settled_state

    x0 = settled_state(1.2, 100.0)
    x0[X_SPOOL_mV] = 3000.0
    x, _, _ = _open_loop(3000.0, 50, x0)  # 0.1 s at a constant supply opening
    m0 = x0[X_PA_Pa] * gas_volume_m3(x0[X_W_mm], PRM, AUG) / (R_AIR_J_PER_KG_K * 295.15)
    m1 = x[X_PA_Pa] * gas_volume_m3(x[X_W_mm], PRM, AUG) / (R_AIR_J_PER_KG_K * 295.15)
    # independent estimate: the supply flow at the mean pressure, times 0.1 s
    pm = 0.5 * (x0[X_PA_Pa] + x[X_PA_Pa])
    assert m1 - m0 == pytest.approx(air_mass_flow_kg_s(pm, 3000.0, PRM, AUG) * 0.1, rel=2e-3)


# ---- augmentation hooks (issue 6 adds the families; the plumbing is here) ----------------------
def test_nominal_augmentation_is_all_zero_and_no_slot_is_reserved_any_more():
    from ref.plant_params import (A_LAG_TAU_FLUID_s, A_VISCO_Pa_s_per_m3, AUG_NAMES, N_AUG, NON_NEGATIVE_SLOTS,
                                  RESERVED_SLOTS, check_aug)

    a = nominal_aug()
    assert a.shape == (N_AUG,) and not a.any()
    check_aug(a)
    assert RESERVED_SLOTS == ()  # issue 6: every family of effects.md has physics
    for slot in AUG_NAMES.values():  # every named slot accepts a (positive) value
        ok = nominal_aug()
        ok[slot] = 1e-3
        check_aug(ok)
    for slot in NON_NEGATIVE_SLOTS:
        bad = nominal_aug()
        bad[slot] = -1.0
        with pytest.raises(ValueError):
            check_aug(bad)
    with pytest.raises(ValueError):
        check_aug(np.zeros(3))
    assert A_VISCO_Pa_s_per_m3 in NON_NEGATIVE_SLOTS and A_LAG_TAU_FLUID_s in NON_NEGATIVE_SLOTS


def test_implemented_hooks_act_through_the_named_terms():
    from ref.plant import gas_dp_dt, measured_air_mmHg, measured_fluid_mmHg
    from ref.plant_params import (A_ELASTIC_K3_Pa_per_mm3, A_GAS_N_MINUS_1, A_OFFSET_AIR_mmHg,
                                  A_ORIF_LAMINAR_Pa_s_per_m3)

    x = np.zeros(NX)
    x[X_W_mm], x[X_PA_Pa] = 10.0, PATM + 10000.0
    a = nominal_aug()
    a[A_ELASTIC_K3_Pa_per_mm3] = 0.5
    assert elastic_pressure_Pa(10.0, PRM, a) - elastic_pressure_Pa(10.0, PRM, AUG) == pytest.approx(500.0)
    a = nominal_aug()
    a[A_OFFSET_AIR_mmHg] = 1.25
    assert measured_air_mmHg(x, PRM, a) - measured_air_mmHg(x, PRM, AUG) == pytest.approx(1.25)
    assert measured_fluid_mmHg(0.5, x, PRM, a) == measured_fluid_mmHg(0.5, x, PRM, AUG)
    a = nominal_aug()
    a[A_GAS_N_MINUS_1] = 0.4  # adiabatic air: 1.4x the isothermal rate
    r0 = gas_dp_dt(1.1e5, 4e-4, 1e-4, -1e-5, PRM, AUG)
    assert gas_dp_dt(1.1e5, 4e-4, 1e-4, -1e-5, PRM, a) == pytest.approx(1.4 * r0, rel=1e-12)
    a = nominal_aug()
    a[A_ORIF_LAMINAR_Pa_s_per_m3] = 1.0e8
    q = orifice_flow_m3s(10000.0, PRM, a)
    k = 1100.0 / (2 * (0.0228 * 0.0254**2) ** 2)
    assert 1.0e8 * q + k * q * q == pytest.approx(10000.0, rel=1e-10)  # dp = R q + k q^2


def test_numba_cache_guard_drops_caches_when_a_source_changes(tmp_path):
    from ref import numba_cache_guard as g

    for pkg in g.PACKAGES:
        (tmp_path / pkg / "__pycache__").mkdir(parents=True)
    (tmp_path / "ref" / "pump.py").write_text("# pump\n")
    (tmp_path / "verify" / "engines.py").write_text("# engines\n")
    kernel = tmp_path / "ref" / "__pycache__" / "closed_loop._loop_kernel_float-1.py311.nbi"
    other = tmp_path / "verify" / "__pycache__" / "engines.run-2.py311.nbc"
    pyc = tmp_path / "ref" / "__pycache__" / "plant.cpython-311.pyc"
    for f in (kernel, other, pyc):
        f.write_text("x")
    assert g.ensure_fresh(tmp_path) is True  # no stamp yet: every numba cache dropped, .pyc kept
    assert not kernel.exists() and not other.exists() and pyc.exists()
    kernel.write_text("x")
    assert g.ensure_fresh(tmp_path) is False  # unchanged sources: kept
    assert kernel.exists()
    (tmp_path / "ref" / "pump.py").write_text("# edited\n")  # a callee of the kernel changes
    assert g.ensure_fresh(tmp_path) is True
    assert not kernel.exists()
    (tmp_path / "verify" / "engines.py").write_text("# edited too\n")  # so does a verify kernel module
    kernel.write_text("x")
    assert g.ensure_fresh(tmp_path) is True and not kernel.exists()
