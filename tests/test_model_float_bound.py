"""The integer model against the float reference: the derived bounds hold, and are tight (<= 4x observed).

Inputs are the same ADC codes for both; the float controller (ref.float_controller)
gets each code's bin-midpoint voltage. Bounds are ``ref.int_model_bounds``
(derivation in docs/model_float_bound.md). Every output fails the test if any
input breaks its bound, and also if its bound is more than 4x the largest
difference observed over the inputs tried.
"""

from __future__ import annotations

import numpy as np
import pytest

from ref import float_controller as fc
from ref.datapath_constants import build_constants
from ref.int_model_bounds import code_midpoint_volts, float_bounds, float_run, float_sweep

TIGHT = 4.0
C = build_constants().as_dict()
STAIRCASE = (3277, 4915, 6554, 8192)  # 0.8, 1.2, 1.6, 2.0 mL/mmHg in Q4.12


@pytest.fixture(scope="module")
def B():
    return float_bounds()


def _run_unsupervised(m, adc: np.ndarray, chunk: int = 200):
    """Constant codes for longer than CK_STUCK_TICKS: run in chunks and zero the frozen-code
    counters between them, so the arithmetic (not the sensor supervision, tested in
    tests/test_firmware_supervision.py) is what this compares with the float reference."""
    from ref import int_model as M

    outs = []
    for a in range(0, len(adc), chunk):
        m.st[[M.S_STUCK_FLUID, M.S_STUCK_AIR, M.S_STUCK_DEFL]] = 0
        outs.append(m.run(adc[a:a + chunk]).out)
    return M.StreamResult(np.concatenate(outs), np.zeros(0, np.uint8), np.zeros(len(adc) + 1, np.int64))


def _model_template(slope_q: int, icpt_q: int):
    from golden import protocol as P
    from verify.model_runtime import new_model

    m = new_model()
    m.rx(P.encode_set_enable(1) + P.encode_set_curve(slope_q, icpt_q, q=True))
    for _ in range(-(-C["CK_SP_TABLE_LEN"] // C["CK_SP_FILL_PER_TICK"]) + 1):  # fill, then swap
        m.tick(400, 100, 500)
    m.pop_replies()
    assert m.get("slope_q4_12") == slope_q
    return m


def _float_template(slope_q: int, icpt_q: int) -> np.ndarray:
    _, f = fc.new_state(enabled=True, slope_mL_per_mmHg=slope_q / 4096.0, intercept_mL=icpt_q / 64.0)
    return f


def _check(name: str, diff: np.ndarray, bound: np.ndarray | float) -> tuple[float, float]:
    bound = np.broadcast_to(np.asarray(bound, dtype=float), diff.shape)
    bad = np.flatnonzero(diff > bound * (1 + 1e-12) + 1e-12)
    assert bad.size == 0, f"{name}: bound broken at row {bad[0]}: |diff| {diff[bad[0]]:.6g} > {bound[bad[0]]:.6g}"
    return float(diff.max()), float(bound.max())


def _tight(name: str, obs: float, bound: float) -> None:
    assert bound <= TIGHT * obs, f"{name}: bound {bound:.6g} is more than {TIGHT}x the largest difference {obs:.6g}"


def _sweep(m, adc, integ):
    from verify.model_runtime import model_sweep

    return model_sweep(m.st, m.k, adc, integ)


def test_pressure_and_volume_every_code(B):
    codes = np.arange(1024)
    adc = np.stack([codes, codes[::-1], codes], axis=1)
    out = _sweep(_model_template(3277, 6400), adc, np.zeros(1024, np.int64))
    fo = float_sweep(_float_template(3277, 6400), code_midpoint_volts(adc), np.zeros(1024))
    lsb = B.v_lsb_mL
    obs_p, bnd_p = _check("p_fluid", np.abs(out[:, 6] * lsb - fo[:, 1]), B.p_mmHg)
    obs_a, _ = _check("p_air", np.abs(out[:, 7] * lsb - fo[:, 2]), B.p_mmHg)
    _tight("pressure", max(obs_p, obs_a), bnd_p)
    obs_v, bnd_v = _check("v", np.abs(out[:, 2] * lsb - fo[:, 3]), B.v_per_code_mL)
    _tight("v", obs_v, bnd_v)


def test_set_point_and_error_over_curves(B):
    codes = np.arange(1024)
    lsb = B.v_lsb_mL
    obs_all, bnd_all = 0.0, 0.0
    slopes = (*STAIRCASE, 1, 409, 12000, C["CK_SLOPE_MAX_Q4_12"])
    for sq in slopes:
        for iq in (0, 6400, 3333, C["CK_INTERCEPT_MAX_Q9_6"]):
            m = _model_template(sq, iq)
            f, d = np.meshgrid(codes, codes[::7], indexing="ij")
            adc = np.stack([f.ravel(), np.full(f.size, 100), d.ravel()], axis=1)
            out = _sweep(m, adc, np.zeros(len(adc), np.int64))
            fo = float_sweep(_float_template(sq, iq), code_midpoint_volts(adc), np.zeros(len(adc)))
            obs, bnd = _check(f"v_set slope {sq} icpt {iq}", np.abs(out[:, 3] * lsb - fo[:, 4]), B.v_set_mL(sq))
            if sq in STAIRCASE:
                obs_all, bnd_all = max(obs_all, obs), max(bnd_all, bnd)
            _check(f"e slope {sq} icpt {iq}", np.abs(out[:, 4] * lsb - fo[:, 5]),
                   B.v_set_mL(sq) + B.v_per_code_mL[adc[:, 2]])
    _tight("v_set (staircase curves)", obs_all, bnd_all)


@pytest.fixture(scope="module")
def pi_rows():
    """Every (fluid, deflection) code pair of the 0.8 mL/mmHg curve x integrator values, one tick each."""
    codes = np.arange(1024)
    f, d = np.meshgrid(codes, codes, indexing="ij")
    base = np.stack([f.ravel(), np.full(f.size, 100), d.ravel()], axis=1)
    imax = C["CK_INTEG_MAX_Q12_19"]
    rows = []
    m = _model_template(3277, 6400)
    ft = _float_template(3277, 6400)
    for iv in (0, -(200 << 19), imax - (1 << 19)):
        integ = np.full(len(base), iv, dtype=np.int64)
        out = _sweep(m, base, integ)
        fo = float_sweep(ft, code_midpoint_volts(base), integ / 2**19 / float_bounds().codes_per_mV)
        rows.append((base, integ, out, fo))
    return rows


def test_e_increment_and_dac_one_tick(B, pi_rows):
    lsb = B.v_lsb_mL
    cpm = B.codes_per_mV
    obs = {"e": 0.0, "inc": 0.0, "dac": 0.0}
    bnd = {"e": 0.0, "inc": 0.0, "dac": 0.0}
    for base, integ, out, fo in pi_rows:
        e_bound = B.v_set_mL(3277) + B.v_per_code_mL[base[:, 2]]
        o, b = _check("e", np.abs(out[:, 4] * lsb - fo[:, 5]), e_bound)
        obs["e"], bnd["e"] = max(obs["e"], o), max(bnd["e"], b)
        i_in = integ / 2**19
        dq = out[:, 1] / 2**19 - i_in
        df = fo[:, 0] * cpm - i_in
        lim = C["CK_INTEG_MAX_Q12_19"] / 2**19
        # same anti-windup branch: neither held, neither at the clamp
        same = (np.abs(out[:, 1] / 2**19) < lim) & (np.abs(fo[:, 0] * cpm) < lim - 1e-9) & \
               ((out[:, 5] & C.get("CK_FLAG_WINDUP_HOLD", 16)) == 0) & (np.abs(df) > 0)
        same &= np.sign(dq) == np.sign(df)
        assert same.sum() > 20_000  # the unsaturated band of errors, where the PI is linear
        e_abs = np.abs(fo[:, 5])
        o, b = _check("inc", np.abs(dq - df)[same], B.inc_codes(e_bound, e_abs)[same])
        obs["inc"], bnd["inc"] = max(obs["inc"], o), max(bnd["inc"], b)
        o, b = _check("dac", np.abs(out[:, 0] - fo[:, 6] * cpm)[same], B.dac_codes(e_bound, e_abs)[same])
        obs["dac"], bnd["dac"] = max(obs["dac"], o), max(bnd["dac"], b)
    for k in obs:
        _tight(k, obs[k], bnd[k])


def test_integrator_after_n_ticks(B):
    """Constant inputs with a small error (no clamp, no hold): the integrator difference after n ticks."""
    n = 1500
    lsb = B.v_lsb_mL
    cpm = B.codes_per_mV
    m0 = _model_template(3277, 6400)
    codes = np.arange(1024)
    f, d = np.meshgrid(codes[::3], codes, indexing="ij")
    base = np.stack([f.ravel(), np.full(f.size, 100), d.ravel()], axis=1)
    one = _sweep(m0, base, np.zeros(len(base), np.int64))
    plausible = ((base[:, 0] >= C["CK_P_CODE_MIN"]) & (base[:, 0] <= C["CK_P_CODE_MAX"])
                 & (base[:, 2] >= C["CK_DEFL_CODE_MIN"]) & (base[:, 2] <= C["CK_DEFL_CODE_MAX"]))
    small = np.flatnonzero((np.abs(one[:, 4] * lsb) < 1.5) & plausible)  # no sensor fault
    rng = np.random.default_rng(3)
    pick = rng.choice(small, size=min(40, small.size), replace=False)
    best = (0.0, 1.0)
    for i in pick:
        m = _model_template(3277, 6400)
        adc = np.repeat(base[i:i + 1], n, axis=0)
        r = _run_unsupervised(m, adc)
        ft = _float_template(3277, 6400)
        fo = float_run(ft, code_midpoint_volts(adc))
        assert np.all((r.out[:, 5] & 0x30) == 0)  # no hold, no clamp in the model
        diff = np.abs(r.out[:, 1] / 2**19 - fo[:, 0] * cpm)
        e_bound = B.v_set_mL(3277) + B.v_per_code_mL[base[i, 2]]
        k = np.arange(1, n + 1)
        bound = k * B.inc_codes(e_bound, np.abs(fo[:, 5]))
        _check(f"integ after n ticks, codes {base[i].tolist()}", diff, bound)
        if diff[-1] / bound[-1] > best[0] / best[1]:
            best = (float(diff[-1]), float(bound[-1]))
    _tight(f"integrator after {n} ticks", *best)
