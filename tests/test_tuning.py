"""Controller design on the model: Q-format gains, the margin code on analytic loops, the linearisation,
the step metrics, and a quick tuning run."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as hst

from ref.errors import KitError
from verify import tuning as T


# ---- gains in the firmware's formats ---------------------------------------------------------
def test_the_papers_gains_round_to_the_firmware_constants():
    from ref.datapath_constants import build_constants

    c = build_constants()
    g = T.Gains.design(-200.5, -24.8)
    assert g.kp_q8_7 == c["CK_KP_Q8_7"] and g.ki_q0_15 == c["CK_KI_Q0_15"]
    # the represented values are the integers on their grids
    codes_per_mV = 4096 / 5000
    assert g.kp_mV_per_mL == pytest.approx(c["CK_KP_Q8_7"] / 128 / codes_per_mV, rel=1e-12)
    assert g.ki_mV_per_mL_s * 0.002 == pytest.approx(c["CK_KI_Q0_15"] / 32768 / codes_per_mV, rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(hst.floats(-310, 310), hst.floats(-600, 600))
def test_rounding_is_to_the_nearest_grid_point(kp, ki):
    g = T.Gains.design(kp, ki)
    lim = T.gain_limits()
    assert abs(g.kp_mV_per_mL - kp) <= lim["kp_lsb_mV_per_mL"] / 2 + 1e-9
    assert abs(g.ki_mV_per_mL_s - ki) <= lim["ki_lsb_mV_per_mL_s"] / 2 + 1e-9
    assert -32768 <= g.kp_q8_7 <= 32767 and -32768 <= g.ki_q0_15 <= 32767


def test_gains_outside_int16_are_refused():
    lim = T.gain_limits()
    with pytest.raises(KitError):
        T.Gains.design(-lim["kp_max_mV_per_mL"] * 1.01, -24.8)
    with pytest.raises(KitError):
        T.Gains.design(-200.5, -lim["ki_max_mV_per_mL_s"] * 1.01)
    with pytest.raises(KitError):
        T.Gains.design(float("nan"), -24.8)
    # Ki*Ts is what is stored: at 2 kHz the same Ki fits with room, the limit scales with 1/Ts
    assert T.gain_limits(0.0005)["ki_max_mV_per_mL_s"] == pytest.approx(4 * lim["ki_max_mV_per_mL_s"])


# ---- margins on analytic loops ----------------------------------------------------------------
@pytest.mark.parametrize("kts", [0.1, 0.5, 1.0, 1.5])
def test_margins_of_a_discrete_integrator_loop(kts):
    """L(z) = K Ts/(z - 1): phase -(90 + w Ts/2) deg reaches -180 at Nyquist, where |L| = K Ts/2,
    so GM = 20 log10(2/(K Ts)); |L| = 1 at w Ts = 2 asin(K Ts/2), PM = 90 - (w Ts/2) deg."""
    ts = 0.002
    w = np.logspace(-2, math.log10(math.pi / ts), 20000)
    w[-1] = math.pi / ts
    z = np.exp(1j * w * ts)
    m = T.margins_from_response(w, kts / (z - 1.0))
    assert m["gm_dB"] == pytest.approx(20 * math.log10(2 / kts), abs=1e-6)
    wc_ts = 2 * math.asin(kts / 2)
    assert m["pm_deg"] == pytest.approx(90 - math.degrees(wc_ts / 2), abs=0.01)
    assert m["w_gc_rad_s"] == pytest.approx(wc_ts / ts, rel=1e-3)


def test_margins_of_a_continuous_third_order_loop():
    """L(s) = K/(s+1)^3: phase -180 at w = sqrt(3) where |L| = K/8, so GM = 20 log10(8/K)."""
    w = np.logspace(-2, 2, 40000)
    s = 1j * w
    for k in (2.0, 4.0):
        m = T.margins_from_response(w, k / (s + 1) ** 3)
        assert m["gm_dB"] == pytest.approx(20 * math.log10(8 / k), abs=1e-3)
        assert m["w_pc_rad_s"] == pytest.approx(math.sqrt(3), rel=1e-3)
        wc = math.sqrt(k ** (2 / 3) - 1)
        assert m["pm_deg"] == pytest.approx(180 - 3 * math.degrees(math.atan(wc)), abs=0.05)


@settings(max_examples=50, deadline=None)
@given(hst.floats(0.05, 3.0), hst.floats(0.0, 0.5))
def test_closed_loop_radius_matches_the_characteristic_polynomial(kp_ts, ki_ts2):
    """Plant x+ = x - Ts u (e = x): with the PI, (z-1)^2 + (z-1) Kp Ts + z Ki Ts^2 = 0."""
    ts = 0.002
    g = T.Gains(kp_ts / ts, ki_ts2 / ts ** 2, ts)
    r = T.closed_loop_radius(np.array([[1.0]]), np.array([-ts]), np.array([1.0]), g)
    roots = np.roots([1.0, -2.0 + kp_ts + ki_ts2, 1.0 - kp_ts])
    assert r == pytest.approx(max(1e-300, np.max(np.abs(roots))), rel=1e-9, abs=1e-12)


# ---- the linearised bench -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def lin_centre():
    op = T.design_grid()[0]
    return op, T.linearise(op)


def test_the_linearisation_point_is_an_equilibrium(lin_centre):
    from ref.membrane import deflection_from_volume_mm
    from ref.plant import X_PA_Pa, X_W_mm, elastic_pressure_Pa, initial_state, rhs
    from ref.plant_params import nominal_aug, pack_plant

    op, lp = lin_centre
    pb = T.plant_bench(op)
    prm = pack_plant(pb)
    w = float(deflection_from_volume_mm(lp.point["v_mL"], pb.membrane))
    pa_g = lp.point["p_fluid_mmHg"] - elastic_pressure_Pa(w, prm, nominal_aug()) / 133.322387415
    x = initial_state(w, pa_g, 2407.5, prm)
    dx = np.zeros_like(x)
    rhs(0.0, x, 2407.5, lp.point["q_mean_mL_s"] * 1e-6, prm, nominal_aug(), dx)
    assert abs(dx[X_W_mm]) < 1e-9 and abs(dx[X_PA_Pa]) < 1e-6
    assert lp.point["p_fluid_mmHg"] == pytest.approx(T.DESIGN_P_MEAN_mmHg, rel=1e-6)
    # filling raises the air pressure, more fluid volume lowers the error
    assert lp.B_fill[1] > lp.B_vent[1] > 0 and lp.C_e[0] < 0 and lp.C_e[1] > 0


def test_the_gain_margin_is_where_the_eigenvalues_leave_the_unit_circle(lin_centre):
    """Independent of the frequency response: scale the PI by the GM and watch the closed-loop poles."""
    _, lp = lin_centre
    g = T.Gains.design(-200.5, -24.8)
    m = T.loop_margins(lp, g, "fill")
    assert m["stable"] and 0 < m["gm_dB"] < 40
    a, b, c = lp.state_space("fill")
    ad, bd, cd = T.discretise(a, b, c, g.ts_s)
    k = 10 ** (m["gm_dB"] / 20)
    below = T.Gains(g.kp_mV_per_mL * k * 0.98, g.ki_mV_per_mL_s * k * 0.98, g.ts_s)
    above = T.Gains(g.kp_mV_per_mL * k * 1.02, g.ki_mV_per_mL_s * k * 1.02, g.ts_s)
    assert T.closed_loop_radius(ad, bd, cd, below) < 1.0 < T.closed_loop_radius(ad, bd, cd, above)


def test_discretise_matches_the_scalar_formula():
    a, b, c = np.array([[-3.0]]), np.array([2.0]), np.array([1.0])
    ad, bd, _ = T.discretise(a, b, c, 0.1)
    assert ad[0, 0] == pytest.approx(math.exp(-0.3)) and bd[0] == pytest.approx(2 / 3 * (1 - math.exp(-0.3)))


# ---- the step metrics -------------------------------------------------------------------------------
def test_the_papers_gains_settle_the_papers_step_within_one_beat():
    r = T.simulate_step(T.PAPER_POINT, T.Gains.design(-200.5, -24.8), beats_after=4)
    assert r.settled and r.settling_beats <= 1 and not r.diverged
    assert all(abs(s - 1.6) < 0.16 for s in r.slope_sys[1:] + r.slope_dia[1:])
    assert r.rms_e_mL < 5.0


def test_a_weak_controller_is_seen_not_to_track():
    r = T.simulate_step(T.PAPER_POINT, T.Gains.design(-5.0, -0.5), beats_after=4)
    assert r.rms_e_mL > 5 * T.simulate_step(T.PAPER_POINT, T.Gains.design(-200.5, -24.8), beats_after=4).rms_e_mL
    assert not r.settled


def test_perturbed_bench_moves_only_what_it_names():
    op = T.design_grid()[0]
    b0 = T.plant_bench(op)
    b = T.perturbed_bench(op, {"va0": 0.2, "deadband_lo": -0.2})
    assert b.air.v_air0_mL == pytest.approx(1.2 * b0.air.v_air0_mL)
    assert b.valve.deadband_lo_mV == pytest.approx(b0.valve.deadband_lo_mV - 0.2 * 165.0)
    assert b.valve.deadband_hi_mV == b0.valve.deadband_hi_mV and b.membrane == b0.membrane
    s = T.robustness_samples(3, seed=1)
    assert len(s) == 2 * len(T.ESTIMATES) + 3 and all(abs(v) <= 0.2 for d in s for v in d.values())


@pytest.mark.slow
def test_quick_tuning_run_meets_its_constraints():
    res = T.tune(quick=True)
    t = res["tuned"]
    assert t["feasible"] and t["min_gm_dB"] >= T.MIN_GM_dB and t["min_pm_deg"] >= T.MIN_PM_deg
    g = t["gains"]
    c = 4096 / 5000
    assert g["kp_mV_per_mL"] == pytest.approx(g["kp_q8_7"] / 128 / c) and isinstance(g["kp_q8_7"], int)
    assert g["ki_mV_per_mL_s"] * g["ts_s"] == pytest.approx(g["ki_q0_15"] / 32768 / c)
    # the chosen candidate is the cheapest feasible one tried
    feas = [r["cost"] for r in res["search"] if r["feasible"]]
    assert t["cost"] == pytest.approx(min(feas))
    # every point reports margins on both valve sides; the stronger (filling) side binds
    for p in t["points"]:
        assert p["gm_dB"] == min(p["gm_fill_dB"], p["gm_vent_dB"])
    assert res["paper"]["gains"]["kp_q8_7"] == -21024
    assert res["robustness"]["tuned"]["n"] == 2 * len(T.ESTIMATES)


def test_an_unstable_design_is_ruled_out_without_simulation():
    g = T.Gains.design(-300.0, -24.8, 1.0 / 50.0)  # the paper's design run at 50 Hz with a higher Kp
    ev = T.evaluate(g, [T.PAPER_POINT])
    assert not ev.stable and not ev.feasible and ev.cost() == math.inf
    assert ev.margins[0]["radius"] > 1.0 and ev.margins[0]["gm_dB"] < 0


def test_the_bit_exact_plug_with_the_papers_integers_is_the_firmware_model():
    """Patching the gains into the model's constants changes nothing when they are the firmware's own."""
    from ref.closed_loop import run_closed_loop
    from verify.model_runtime import model_plug

    g = T.Gains.design(-200.5, -24.8)
    runs = [run_closed_loop(1.0, [], controller=plug, initial_curve=(1.2, 100.0), seed=3)
            for plug in (T.bit_exact_plug(g, 1.2, 100.0), model_plug(True, 1.2, 100.0))]
    assert np.array_equal(runs[0].ticks["u_mV"].to_numpy(), runs[1].ticks["u_mV"].to_numpy())
    # and other integers do change the output
    other = run_closed_loop(1.0, [], controller=T.bit_exact_plug(T.Gains.design(-150.0, -24.8), 1.2, 100.0),
                            initial_curve=(1.2, 100.0), seed=3)
    assert not np.array_equal(other.ticks["u_mV"].to_numpy(), runs[0].ticks["u_mV"].to_numpy())
    with pytest.raises(ValueError):
        T.bit_exact_plug(T.Gains.design(-200.5, -24.8, exact=True), 1.2, 100.0)
