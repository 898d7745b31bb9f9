"""The hybrid controller: the firmware's datapath with every quantisation source switchable.

One numba controller plug (``ref.closed_loop`` contract) that runs the tick of
``docs/datapath.md`` step by step; each rounding source is a bit of ``mask``:
set = quantised exactly as the firmware does it, clear = exact (float64).

============  ==========================================================================
bit           quantised (firmware)                 /  exact
============  ==========================================================================
ADC_P         fluid code ``floor(V/Vref*2^b)``,    /  continuous pressure from the volts
              pressure at the code's bin middle       (table index ``V/Vref*2^b - 1/2``)
ADC_AIR       air code -> Q9.6 vs the ceil limit   /  float pressure vs 5 psi (safety only)
ADC_W         deflection code, bin middle          /  continuous deflection
VOL_RES       volume from the 65-entry table,      /  the membrane model's volume
              linearly interpolated                   at the deflection
VOL_ENTRY     table entries in Q9.6 and the        /  entries (or the volume) unrounded
              interpolation rounded half up
SP_RES        set point from the 65-entry table    /  the curve at the pressure
              indexed by the fluid code, interp.
SP_ENTRY      entries in Q9.6 (the firmware's      /  entries (or the set point) unrounded
              integer fill), interp. rounded
SLOPE_FMT     host slope Q4.12, intercept Q9.6     /  the slope and intercept as set
PI            e in Q9.6, Kp Q8.7, Ki*Ts Q0.15,     /  the float PI in mV (ref.float_controller)
              integrator Q12.19, output Q18.13,
              the firmware's rounding terms
DAC           output code ``round(u)`` clamped     /  continuous command
FILL          a linear curve takes effect 12 ticks /  next tick (not rounding: the firmware's
              after it arrives (13 x 5 entries)       timing, a switch so ALL == firmware)
============  ==========================================================================

``mask = ALL`` equals the bit-exact integer model ``ref.int_model`` tick for tick
(every record field; ``tests/test_hybrid_controller.py``); ``mask = 0`` equals the
float reference ``ref.float_controller`` to float precision. Where an exact
stage feeds a quantised one, the quantised stage rounds its input the way the
firmware rounds that word (e.g. a float ``e`` entering the integer PI is rounded
to Q9.6, half up); where a table is quantised but its index exact, the
interpolation fraction is continuous. Alternative word lengths: the integer
constants come from ``ref.datapath_constants.build_constants(fmt)`` (packed by
``ref.int_model.build_model_constants``), and the output DAC may have any width
(``dac_bits``) with the PI kept in 12-bit code units (a DAC the int model's
constants cannot express).

Also here: ``int_model_plug``, the integer model ITSELF (``ref.int_model.ck_tick``)
as a closed-loop plug, so a budget compares against the real thing.

Never: compute a number differently from the firmware when its bit is set, or
read plant internals (only the three voltages and codes).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ref import float_controller as fc
from ref import int_model as M
from ref.bench_params import BENCH, Bench
from ref.datapath_constants import DEFAULT_FORMAT, DatapathFormat
from ref.host_commands import CMD_ENABLE, CMD_SET_INTEGRATOR, CMD_SET_LINEAR, CMD_SET_TABLE



# ---- source bits -----------------------------------------------------------------------
Q_ADC_P = 1 << 0
Q_ADC_AIR = 1 << 1
Q_ADC_W = 1 << 2
Q_VOL_RES = 1 << 3
Q_VOL_ENTRY = 1 << 4
Q_SP_RES = 1 << 5
Q_SP_ENTRY = 1 << 6
Q_SLOPE_FMT = 1 << 7
Q_PI = 1 << 8
Q_DAC = 1 << 9
Q_FILL = 1 << 10
ALL = (1 << 11) - 1
NONE = 0

SOURCE_BITS: dict[str, int] = {
    "adc_fluid": Q_ADC_P, "adc_air": Q_ADC_AIR, "adc_defl": Q_ADC_W, "vol_table_res": Q_VOL_RES,
    "vol_table_entry": Q_VOL_ENTRY, "sp_table_res": Q_SP_RES, "sp_table_entry": Q_SP_ENTRY,
    "slope_intercept_fmt": Q_SLOPE_FMT, "pi_arith": Q_PI, "dac": Q_DAC, "fill_latency": Q_FILL,
}
SOURCE_TEXT: dict[str, str] = {
    "adc_fluid": "10-bit ADC of the fluid pressure (set-point index)",
    "adc_air": "10-bit ADC of the air pressure (safety comparator only)",
    "adc_defl": "10-bit ADC of the membrane deflection",
    "vol_table_res": "volume table: 65 entries, linear interpolation (vs the membrane model)",
    "vol_table_entry": "volume table: Q9.6 entries and rounded interpolation",
    "sp_table_res": "set-point table: 65 entries indexed by the fluid code, interpolation",
    "sp_table_entry": "set-point table: Q9.6 entries (integer fill), rounded interpolation",
    "slope_intercept_fmt": "host slope Q4.12 and intercept Q9.6",
    "pi_arith": "PI: e Q9.6, Kp Q8.7, Ki*Ts Q0.15, integrator Q12.19, output Q18.13, rounding terms",
    "dac": "12-bit DAC output code",
    "fill_latency": "linear-curve fill latency, 12 ticks (timing, not rounding)",
}

# ---- ist layout ------------------------------------------------------------------------
I_MASK = 0
I_DAC_BITS = 1
I_INTEG = 2  # integ_q12_19 (PI quantised)
I_DAC = 3  # last output code (DAC quantised) or round(u) in codes
I_V_Q = 4  # record fields as integers: round-half-up of the Q9.6 value (exact when quantised)
I_VSET_Q = 5
I_E_Q = 6
I_FLAGS = 7
I_PF_Q = 8
I_PA_Q = 9
I_ENABLED = 10
I_FILLING = 11  # ticks left of a linear fill (FILL set)
I_PENDING = 12
I_PEND_KIND = 13  # 0 linear, 1 table
I_PEND_ROW = 14
I_SP_LEN = 15
I_SP_SHIFT = 16
I_VOL_LEN = 17
I_ADC_BITS = 18
I_FILL_TICKS = 19
I_OFF_K = 20  # where the int model constant array k starts in ist
# sensor supervision on the integer codes (the firmware's ck_supervise, never masked: a
# safety check, not a rounding source)
I_FAULT = 21
I_LAST_P = 22
I_LAST_A = 23
I_LAST_W = 24
I_STUCK_P = 25
I_STUCK_A = 26
I_STUCK_W = 27
I_ANCHOR_Q = 28
I_MOVED = 29
N_IHDR = 32

# ---- fst layout (after the float controller's slots 0..47) ------------------------------
F_VREF = 48
F_PEND_SLOPE_EFF = 49
F_PEND_INTERCEPT_EFF = 50
F_MV_PER_CODE12 = 51
F_DAC_FS_mV = 52
# analysis hook (verify.budget_analytic): white noise of these rms values added at the
# quantisers' injection points of the EXACT path; all zero (off) by default.
F_INJ_P = 54  # mmHg, on the fluid pressure the set point is taken at
F_INJ_W = 55  # mm, on the deflection
F_INJ_V = 56  # mL, on the measured volume
F_INJ_VSET = 57  # mL, on the set point
F_INJ_E = 58  # mL, on the PI's input
F_INJ_U = 59  # mV, on the command
F_INJ_ON = 60
N_INJ = 6
N_FHDR = 64  # active set-point nodes at N_FHDR, staging after, then the float volume table


@njit(cache=True)
def _rhu(x: float) -> float:
    """Round half up to an integer (the firmware's 'add half an LSB, then shift')."""
    return math.floor(x + 0.5)


@njit(cache=True)
def _phys(v: float, f: np.ndarray, base: int) -> float:
    return f[base] + (v - f[base + 1]) / f[base + 2]


@njit(cache=True)
def _code(v: float, vref: float, n_codes: float) -> int:
    c = math.floor(v / vref * n_codes)  # the plant's ADC formula (ref.sensors.adc_code)
    if c < 0.0:
        return 0
    if c > n_codes - 1.0:
        return int(n_codes - 1.0)
    return int(c)


@njit(cache=True)
def _cont_code(v: float, vref: float, n_codes: float) -> float:
    """The continuous code position of a voltage: code c's bin middle sits at c exactly."""
    c = v / vref * n_codes - 0.5
    if c < 0.0:
        return 0.0
    if c > n_codes - 1.0:
        return n_codes - 1.0
    return c


@njit(cache=True)
def _interp(tab: np.ndarray, base: int, c: float, shift: int, rounded: bool) -> float:
    """Linear interpolation of a table with an entry every 2^shift codes, at code position c.
    rounded: entries are Q9.6 integers (in mL) and the step is rounded half up to Q9.6 -- for an
    integer c exactly the firmware's ``T[j] + ((d*f + 2^(S-1)) >> S)``."""
    step = float(1 << shift)
    j = int(math.floor(c / step))
    fr = c - j * step
    lo = tab[base + j]
    d = tab[base + j + 1] - lo
    if rounded:
        return lo + _rhu(d * 64.0 * fr / step) / 64.0
    return lo + d * fr / step


@njit(cache=True)
def _volume_mL(f: np.ndarray, w: float) -> float:
    w2 = w * w
    return w * (f[fc.C_VM1] + w2 * (f[fc.C_VM3] + w2 * f[fc.C_VM5])) - f[fc.C_V_ZERO]


@njit(cache=True)
def _p_q9_6(k: np.ndarray, code: int) -> int:
    return M._i16(M._i32(code * k[M.K_P_GAIN] + k[M.K_P_OFFSET]) >> k[M.K_P_CONV_SHIFT])


@njit(cache=True)
def _fill_nodes(ist: np.ndarray, f: np.ndarray, tables: np.ndarray, k: np.ndarray, base: int, kind: int,
                row: int, slope_eff: float, intercept_eff: float, slope_q: int, intercept_q: int,
                p_lo: float, p_hi: float) -> None:
    """Set-point nodes (mL) of a curve at the codes j << S, as the mask says they are formed."""
    mask = ist[I_MASK]
    n = ist[I_SP_LEN]
    sh = ist[I_SP_SHIFT]
    nc = float(1 << ist[I_ADC_BITS])
    entry_q = (mask & Q_SP_ENTRY) != 0
    dbg = np.zeros((M.N_DBG, 5), dtype=np.int64)
    for j in range(n):
        code = j << sh
        if kind == 0:
            if entry_q:
                p_q = _p_q9_6(k, code)
                if (mask & Q_SLOPE_FMT) != 0:  # the firmware's integer fill, integer for integer
                    v = M.ck_linear_entry(k, dbg, code * k[M.K_P_GAIN] + k[M.K_P_OFFSET], slope_q, intercept_q)
                    f[base + j] = v / 64.0
                else:  # the same formula on the unrounded slope/intercept, rounded half up
                    v = _rhu(intercept_eff * 64.0 + slope_eff * p_q)
                    f[base + j] = min(32767.0, max(-32768.0, v)) / 64.0
            else:
                p = _phys((code + 0.5) * f[F_VREF] / nc, f, fc.C_F_PHYS_LO)
                f[base + j] = intercept_eff + slope_eff * p
        else:
            if entry_q:
                f[base + j] = tables[row + 1, j] / 64.0  # the host's Q9.6 entries (row + 1)
            else:
                p = _phys((code + 0.5) * f[F_VREF] / nc, f, fc.C_F_PHYS_LO)
                f[base + j] = fc._table_lookup(tables, row, p_lo, p_hi, p)


@njit(cache=True)
def _stuck(ist: np.ndarray, k: np.ndarray, code: int, i_last: int, i_ticks: int) -> int:
    if code != ist[i_last]:
        ist[i_last] = code
        ist[i_ticks] = 0
        return 0
    if ist[i_ticks] < k[M.K_STUCK_TICKS]:
        ist[i_ticks] += 1
    return 1 if ist[i_ticks] >= k[M.K_STUCK_TICKS] else 0


@njit(cache=True)
def _supervise(ist: np.ndarray, k: np.ndarray, code_p: int, code_a: int, code_w: int, v_set_q: int) -> int:
    """The firmware's sensor supervision (ref.int_model.ck_supervise), CK_FAULT_* bits."""
    fault = 0
    if code_p < k[M.K_P_CODE_MIN] or code_p > k[M.K_P_CODE_MAX]:
        fault |= k[M.K_FAULT_RANGE_FLUID]
    if code_a < k[M.K_P_CODE_MIN] or code_a > k[M.K_P_CODE_MAX]:
        fault |= k[M.K_FAULT_RANGE_AIR]
    if code_w < k[M.K_DEFL_CODE_MIN] or code_w > k[M.K_DEFL_CODE_MAX]:
        fault |= k[M.K_FAULT_RANGE_DEFL]
    if _stuck(ist, k, code_p, I_LAST_P, I_STUCK_P):
        fault |= k[M.K_FAULT_STUCK_FLUID]
    if _stuck(ist, k, code_a, I_LAST_A, I_STUCK_A):
        fault |= k[M.K_FAULT_STUCK_AIR]
    if code_w != ist[I_LAST_W]:
        ist[I_ANCHOR_Q] = v_set_q
        ist[I_MOVED] = 0
    moved = v_set_q - ist[I_ANCHOR_Q]
    if moved >= k[M.K_STUCK_DV] or moved <= -k[M.K_STUCK_DV]:
        ist[I_MOVED] = 1
    if _stuck(ist, k, code_w, I_LAST_W, I_STUCK_W) and ist[I_MOVED] != 0:
        fault |= k[M.K_FAULT_STUCK_DEFL]
    ist[I_FAULT] = fault
    return fault


@njit(cache=True)
def tick(ist: np.ndarray, f: np.ndarray, tables: np.ndarray, adc0: int, adc1: int, adc2: int,
         volts0: float, volts1: float, volts2: float) -> float:
    """One 500 Hz tick (docs/datapath.md steps 0-5), each stage exact or quantised by the mask."""
    mask = ist[I_MASK]
    k = ist[ist[I_OFF_K]:]
    nsp = ist[I_SP_LEN]
    act = N_FHDR
    stg = N_FHDR + nsp
    vol = N_FHDR + 2 * nsp
    vref = f[F_VREF]
    nc = float(1 << ist[I_ADC_BITS])
    flags = 0

    # 0. fill latency, then swap a pending curve (integrator restarts from zero)
    if ist[I_FILLING] > 0:
        ist[I_FILLING] -= 1
        if ist[I_FILLING] == 0:
            ist[I_PENDING] = 1
    if ist[I_PENDING] != 0:
        ist[I_PENDING] = 0
        for j in range(nsp):
            f[act + j] = f[stg + j]
        f[fc.S_KIND] = float(ist[I_PEND_KIND])
        if ist[I_PEND_KIND] == 0:
            f[fc.S_SLOPE] = f[F_PEND_SLOPE_EFF]
            f[fc.S_INTERCEPT] = f[F_PEND_INTERCEPT_EFF]
        else:
            f[fc.S_ROW] = float(ist[I_PEND_ROW])
            f[fc.S_P_LO] = f[fc.S_PEND_B]
            f[fc.S_P_HI] = f[fc.S_PEND_C]
        ist[I_INTEG] = 0
        f[fc.R_INTEG_mV] = 0.0
        flags |= k[M.K_FLAG_CURVE_SWAPPED]

    inj = f[F_INJ_ON] != 0.0
    if inj and f[F_INJ_ON] > 1.0:  # first tick: seed numba's own generator (not the plant's)
        np.random.seed(int(f[F_INJ_ON]))
        f[F_INJ_ON] = 1.0

    # 1. pressures
    code_p = _code(volts0, vref, nc)
    code_a = _code(volts1, vref, nc)
    code_w = _code(volts2, vref, nc)
    ist[I_PF_Q] = _p_q9_6(k, code_p)
    ist[I_PA_Q] = _p_q9_6(k, code_a)
    if (mask & Q_ADC_P) != 0:
        c_p = float(code_p)
        p_fluid = _phys((code_p + 0.5) * vref / nc, f, fc.C_F_PHYS_LO)
        p_fluid_rb = ist[I_PF_Q] / 64.0
    else:
        c_p = _cont_code(volts0, vref, nc)
        p_fluid = _phys(volts0, f, fc.C_F_PHYS_LO)
        p_fluid_rb = p_fluid
        if inj:
            dp = np.random.normal() * f[F_INJ_P]
            p_fluid += dp
            c_p = min(nc - 1.0, max(0.0, c_p + dp * f[fc.C_F_PHYS_LO + 2] * nc / vref))
    if (mask & Q_ADC_AIR) != 0:
        over = ist[I_PA_Q] >= k[M.K_P_AIR_LIMIT]
        p_air_rb = ist[I_PA_Q] / 64.0
    else:
        p_air_rb = _phys(volts1, f, fc.C_A_PHYS_LO)
        over = p_air_rb >= f[fc.C_P_AIR_LIM]

    # 2. volume
    if (mask & Q_ADC_W) != 0:
        c_w = float(code_w)
        w = _phys((code_w + 0.5) * vref / nc, f, fc.C_W_PHYS_LO)
    else:
        c_w = _cont_code(volts2, vref, nc)
        w = _phys(volts2, f, fc.C_W_PHYS_LO)
        if inj:
            dw = np.random.normal() * f[F_INJ_W]
            w += dw
            c_w = min(nc - 1.0, max(0.0, c_w + dw * f[fc.C_W_PHYS_LO + 2] * nc / vref))
    vol_entry = (mask & Q_VOL_ENTRY) != 0
    if (mask & Q_VOL_RES) != 0:
        if vol_entry:
            v = _interp_k(k, c_w, k[M.K_VOL_SHIFT])
        else:
            v = _interp(f, vol, c_w, k[M.K_VOL_SHIFT], False)
    else:
        v = _volume_mL(f, w)
        if vol_entry:
            v = _rhu(v * 64.0) / 64.0

    # 3. set point, clamped to the operating region
    sp_entry = (mask & Q_SP_ENTRY) != 0
    if (mask & Q_SP_RES) != 0:
        v_set = _interp(f, act, c_p, ist[I_SP_SHIFT], sp_entry)
    else:
        v_set = fc.curve_mL(f, tables, p_fluid)
        if sp_entry:
            v_set = _rhu(v_set * 64.0) / 64.0
    if inj:
        v += np.random.normal() * f[F_INJ_V]
        v_set += np.random.normal() * f[F_INJ_VSET]
    v_set = min(f[fc.C_VSET_MAX], max(f[fc.C_VSET_MIN], v_set))

    # 4. error
    e = v_set - v
    if inj:
        e += np.random.normal() * f[F_INJ_E]

    # sensor supervision (ref.int_model.ck_supervise on the codes and the Q9.6 set point)
    fault = _supervise(ist, k, code_p, code_a, code_w, int(_rhu(v_set * 64.0)))
    air_blind = (fault & k[M.K_FAULT_AIR]) != 0

    # 5. output
    dac_bits = ist[I_DAC_BITS]
    n_dac = float(1 << dac_bits)
    dac_q = (mask & Q_DAC) != 0
    pi_q = (mask & Q_PI) != 0
    if pi_q:
        e_q = M._i16(int(_rhu(e * 64.0)))
        e = e_q / 64.0
    integ = f[fc.R_INTEG_mV]
    if ist[I_ENABLED] == 0 or over or fault != 0:
        if ist[I_ENABLED] == 0 or not (over or air_blind):
            # disabled, or a fluid/deflection fault: closed centre, integrator held
            mode = fc.MODE_DISABLED
            if dac_q:
                if dac_bits == 12:
                    code = float(k[M.K_CENTRE_CODE])
                else:
                    code = _rhu(f[fc.C_CENTRE] * n_dac / f[F_DAC_FS_mV])
                u = code * f[F_DAC_FS_mV] / n_dac
            else:
                u = f[fc.C_CENTRE]
        else:
            mode = fc.MODE_VENT
            u = f[fc.C_VENT]  # code 0: exact in every format
    else:
        mode = fc.MODE_PI
        if pi_q:
            # the firmware's integer PI (ref.int_model.ck_tick step 5), 12-bit code units
            p_term_q13 = M._i32(e_q * k[M.K_KP])
            inc = M._i32(e_q * k[M.K_KI] + M._half(k[M.K_KI_SHIFT])) >> k[M.K_KI_SHIFT]
            cand = M._i32(ist[I_INTEG] + inc)
            sh6 = k[M.K_INTEG_TO_U_SHIFT]
            u_cand = M._i32(k[M.K_CENTRE_Q13] + p_term_q13 + (M._i32(cand + M._half(sh6)) >> sh6))
            if (u_cand > k[M.K_U_MAX_Q13] and inc > 0) or (u_cand < 0 and inc < 0):
                flags |= k[M.K_FLAG_WINDUP_HOLD]
            elif cand > k[M.K_INTEG_MAX]:
                ist[I_INTEG] = k[M.K_INTEG_MAX]
                flags |= k[M.K_FLAG_INTEG_LIMIT]
            elif cand < -k[M.K_INTEG_MAX]:
                ist[I_INTEG] = -k[M.K_INTEG_MAX]
                flags |= k[M.K_FLAG_INTEG_LIMIT]
            else:
                ist[I_INTEG] = cand
            u_q13 = M._i32(k[M.K_CENTRE_Q13] + p_term_q13 + (M._i32(ist[I_INTEG] + M._half(sh6)) >> sh6))
            integ = ist[I_INTEG] / float(1 << 19) * f[F_MV_PER_CODE12]
            if dac_q:
                if dac_bits == 12:
                    code = float(M._i32(u_q13 + M._half(k[M.K_U_FRAC_BITS])) >> k[M.K_U_FRAC_BITS])
                else:
                    code = _rhu(u_q13 / 8192.0 * n_dac / 4096.0)
                if code > n_dac - 1.0:
                    code = n_dac - 1.0
                    flags |= k[M.K_FLAG_SAT_HIGH]
                elif code < 0.0:
                    code = 0.0
                    flags |= k[M.K_FLAG_SAT_LOW]
                u = code * f[F_DAC_FS_mV] / n_dac
            else:
                uc = u_q13 / 8192.0
                if uc > k[M.K_DAC_MAX]:
                    uc = float(k[M.K_DAC_MAX])
                    flags |= k[M.K_FLAG_SAT_HIGH]
                elif uc < 0.0:
                    uc = 0.0
                    flags |= k[M.K_FLAG_SAT_LOW]
                u = uc * f[F_MV_PER_CODE12]
        else:
            # the float PI (ref.float_controller.tick step 5)
            p_term = f[fc.C_KP] * e
            inc_f = f[fc.C_KI_TS] * e
            cand_f = integ + inc_f
            u_cand_f = f[fc.C_CENTRE] + p_term + cand_f
            if (u_cand_f > f[fc.C_U_MAX] and inc_f > 0.0) or (u_cand_f < 0.0 and inc_f < 0.0):
                flags |= k[M.K_FLAG_WINDUP_HOLD]
            else:
                if cand_f > f[fc.C_INTEG_LIM] or cand_f < -f[fc.C_INTEG_LIM]:
                    flags |= k[M.K_FLAG_INTEG_LIMIT]
                integ = min(f[fc.C_INTEG_LIM], max(-f[fc.C_INTEG_LIM], cand_f))
            u = min(f[fc.C_U_MAX], max(0.0, f[fc.C_CENTRE] + p_term + integ))
            if inj:
                u = min(f[fc.C_U_MAX], max(0.0, u + np.random.normal() * f[F_INJ_U]))
            if dac_q:
                code = _rhu(u * n_dac / f[F_DAC_FS_mV])
                code = min(n_dac - 1.0, max(0.0, code))
                u = code * f[F_DAC_FS_mV] / n_dac
            ist[I_INTEG] = int(_rhu(integ / f[F_MV_PER_CODE12] * float(1 << 19)))
    if over:
        flags |= k[M.K_FLAG_OVERPRESSURE]
    if fault != 0:
        flags |= k[M.K_FLAG_SENSOR_FAULT]
    if ist[I_ENABLED] != 0:
        flags |= k[M.K_FLAG_ENABLED]

    f[fc.R_INTEG_mV] = integ
    f[fc.R_P_FLUID_mmHg] = p_fluid_rb
    f[fc.R_P_AIR_mmHg] = p_air_rb
    f[fc.R_V_mL] = v
    f[fc.R_V_SET_mL] = v_set
    f[fc.R_E_mL] = e
    f[fc.R_U_mV] = u
    f[fc.R_MODE] = mode
    ist[I_DAC] = int(_rhu(u * n_dac / f[F_DAC_FS_mV]))
    ist[I_V_Q] = int(_rhu(v * 64.0))
    ist[I_VSET_Q] = int(_rhu(v_set * 64.0))
    ist[I_E_Q] = int(_rhu(e * 64.0))
    ist[I_FLAGS] = flags
    return u


@njit(cache=True)
def _interp_k(k: np.ndarray, c: float, shift: int) -> float:
    """The firmware's volume table (Q9.6 entries in k) at code position c, in mL."""
    step = float(1 << shift)
    j = int(math.floor(c / step))
    fr = c - j * step
    lo = float(k[M.K_VOL_TABLE + j])
    d = float(k[M.K_VOL_TABLE + j + 1]) - lo
    return (lo + _rhu(d * fr / step)) / 64.0


@njit(cache=True)
def event(ist: np.ndarray, f: np.ndarray, tables: np.ndarray, kind: int, a: float, b: float, c: float) -> None:
    """Host commands. A curve's nodes are formed at once; FILL delays the swap like the firmware."""
    mask = ist[I_MASK]
    k = ist[ist[I_OFF_K]:]
    stg = N_FHDR + ist[I_SP_LEN]
    fill = (mask & Q_FILL) != 0
    if kind == CMD_SET_LINEAR:
        slope_q = int(np.rint(a * float(1 << k[M.K_SLOPE_FRAC_BITS])))  # host: nearest, half to even
        intercept_q = int(np.rint(b * 64.0))
        if slope_q < 0 or slope_q > k[M.K_SLOPE_MAX] or intercept_q < k[M.K_INTERCEPT_MIN] \
                or intercept_q > k[M.K_INTERCEPT_MAX]:
            return  # the firmware NAKs it; the curve in effect stays
        if (mask & Q_SLOPE_FMT) != 0:
            s_eff = slope_q / float(1 << k[M.K_SLOPE_FRAC_BITS])
            i_eff = intercept_q / 64.0
        else:
            s_eff = a
            i_eff = b
        _fill_nodes(ist, f, tables, k, stg, 0, 0, s_eff, i_eff, slope_q, intercept_q, 0.0, 0.0)
        f[F_PEND_SLOPE_EFF] = s_eff
        f[F_PEND_INTERCEPT_EFF] = i_eff
        ist[I_PEND_KIND] = 0
        if fill:
            ist[I_PENDING] = 0
            ist[I_FILLING] = ist[I_FILL_TICKS]
        else:
            ist[I_PENDING] = 1
    elif kind == CMD_SET_TABLE:
        if fill and (ist[I_PENDING] != 0 or ist[I_FILLING] != 0):
            return  # TABLE_BEGIN NAKed while a curve is about to take effect
        row = int(a)
        _fill_nodes(ist, f, tables, k, stg, 1, row, 0.0, 0.0, 0, 0, b, c)
        ist[I_PEND_KIND] = 1
        ist[I_PEND_ROW] = row
        f[fc.S_PEND_B] = b
        f[fc.S_PEND_C] = c
        ist[I_PENDING] = 1
    elif kind == CMD_ENABLE:
        ist[I_ENABLED] = 1 if a != 0.0 else 0
        f[fc.S_ENABLED] = 1.0 if a != 0.0 else 0.0
    elif kind == CMD_SET_INTEGRATOR:
        lim = f[fc.C_INTEG_LIM]
        f[fc.R_INTEG_mV] = min(lim, max(-lim, a))
        ist[I_INTEG] = int(_rhu(f[fc.R_INTEG_mV] / f[F_MV_PER_CODE12] * float(1 << 19)))


def new_hybrid_state(k: np.ndarray, mask: int = ALL, fmt: DatapathFormat = DEFAULT_FORMAT,
                     bench: Bench = BENCH, enabled: bool = True, slope_mL_per_mmHg: float = 0.8,
                     intercept_mL: float = 100.0, dac_bits: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(ist, fst)`` of a hybrid controller started on a linear curve (integrator 0).

    ``k``: the integer model's constant array for ``fmt`` (``verify.model_runtime.model_constants``).
    ``dac_bits``: the output DAC's width (default the format's)."""
    from ref.datapath_constants import build_constants

    if not 0 <= int(mask) <= ALL:
        raise ValueError(f"mask must be within 0..{ALL}, got {mask}")
    consts = build_constants(fmt, bench)
    nsp, nvol = fmt.sp_table_len, fmt.vol_table_len
    if int(k[M.K_SP_LEN]) != nsp or int(k[M.K_VOL_LEN]) != nvol:
        raise ValueError("k was built for another DatapathFormat")
    ist = np.zeros(N_IHDR + k.size, dtype=np.int64)
    ist[I_MASK] = int(mask)
    ist[I_DAC_BITS] = fmt.dac_bits if dac_bits is None else int(dac_bits)
    ist[I_ENABLED] = 1 if enabled else 0
    ist[I_SP_LEN] = nsp
    ist[I_SP_SHIFT] = fmt.sp_table_shift
    ist[I_VOL_LEN] = nvol
    ist[I_ADC_BITS] = fmt.adc_bits
    ist[I_FILL_TICKS] = -(-nsp // int(k[M.K_SP_FILL_PER_TICK]))
    ist[I_OFF_K] = N_IHDR
    ist[N_IHDR:] = k
    _, f0 = fc.new_state(bench, enabled, slope_mL_per_mmHg, intercept_mL)
    f = np.zeros(N_FHDR + 2 * nsp + nvol, dtype=np.float64)
    f[:fc.N_FST] = f0
    f[F_VREF] = bench.converters.adc_vref_V
    f[F_MV_PER_CODE12] = bench.converters.dac_full_scale_mV / (1 << fmt.dac_bits)
    f[F_DAC_FS_mV] = bench.converters.dac_full_scale_mV
    f[N_FHDR + 2 * nsp:] = consts.vol_table_real_mL
    # the initial curve, active at once (as at power-up), in the mask's number formats
    ev_tables = np.zeros((2, max(2, nsp)))
    event(ist, f, ev_tables, CMD_SET_LINEAR, float(slope_mL_per_mmHg), float(intercept_mL), 0.0)
    ist[I_FILLING] = 0
    ist[I_PENDING] = 0
    f[N_FHDR:N_FHDR + nsp] = f[N_FHDR + nsp:N_FHDR + 2 * nsp]
    f[fc.S_KIND] = 0.0
    f[fc.S_SLOPE] = f[F_PEND_SLOPE_EFF]
    f[fc.S_INTERCEPT] = f[F_PEND_INTERCEPT_EFF]
    return ist, f


def hybrid_tables(dense_rows: list[np.ndarray], entry_rows: list[np.ndarray]) -> np.ndarray:
    """The ``tables`` array for nonlinear curves: row 2i the dense V(P) row the float path
    interpolates (``ref.closed_loop.curve_table``), row 2i+1 the host's Q9.6 entries
    (``curve.table_q9_6()``); send ``CMD_SET_TABLE`` with ``a = 2i``."""
    n = max([len(r) for r in dense_rows] + [len(r) for r in entry_rows] + [2])
    t = np.zeros((2 * len(dense_rows), n))
    for i, (d, e) in enumerate(zip(dense_rows, entry_rows)):
        if len(d) != n:
            raise ValueError("dense rows must all have the same length, the longest row")
        t[2 * i, :len(d)] = d
        t[2 * i + 1, :len(e)] = np.asarray(e, dtype=float)
    return t


# ---- the integer model itself as a plug ----------------------------------------------------
J_NST = 0
J_NK = 1
N_JHDR = 4


@njit(cache=True)
def int_tick(ist: np.ndarray, f: np.ndarray, tables: np.ndarray, adc0: int, adc1: int, adc2: int,
             volts0: float, volts1: float, volts2: float) -> float:
    """``ref.int_model.ck_tick`` on the ADC codes; u = dac*5000/4096 mV; read-back in physical units."""
    ns = ist[J_NST]
    st = ist[N_JHDR:N_JHDR + ns]
    k = ist[N_JHDR + ns:N_JHDR + ns + ist[J_NK]]
    dbg = np.zeros((M.N_DBG, 5), dtype=np.int64)
    code = M.ck_tick(st, k, dbg, adc0, adc1, adc2)
    st[M.S_TX_COUNT] = 0  # replies are not read in the loop
    mv = f[F_MV_PER_CODE12]
    f[fc.R_INTEG_mV] = st[M.S_INTEG] / float(1 << 19) * mv
    f[fc.R_P_FLUID_mmHg] = st[M.S_P_FLUID] / 64.0
    f[fc.R_P_AIR_mmHg] = st[M.S_P_AIR] / 64.0
    f[fc.R_V_mL] = st[M.S_V] / 64.0
    f[fc.R_V_SET_mL] = st[M.S_V_SET] / 64.0
    f[fc.R_E_mL] = st[M.S_E] / 64.0
    f[fc.R_U_mV] = code * mv
    air_blind = (st[M.S_FAULT] & k[M.K_FAULT_AIR]) != 0
    if st[M.S_ENABLED] == 0:
        f[fc.R_MODE] = fc.MODE_DISABLED
    elif st[M.S_P_AIR] >= k[M.K_P_AIR_LIMIT] or air_blind:
        f[fc.R_MODE] = fc.MODE_VENT
    elif st[M.S_FAULT] != 0:
        f[fc.R_MODE] = fc.MODE_DISABLED  # closed centre on a fluid or deflection fault
    else:
        f[fc.R_MODE] = fc.MODE_PI
    return code * mv


@njit(cache=True)
def int_event(ist: np.ndarray, f: np.ndarray, tables: np.ndarray, kind: int, a: float, b: float, c: float) -> None:
    """Host commands as the host sends them: slope/intercept rounded to nearest (half to even,
    ``golden.protocol``), a table as BEGIN + 65 ENTRY + COMMIT of the Q9.6 row ``a + 1``."""
    ns = ist[J_NST]
    st = ist[N_JHDR:N_JHDR + ns]
    k = ist[N_JHDR + ns:N_JHDR + ns + ist[J_NK]]
    dbg = np.zeros((M.N_DBG, 5), dtype=np.int64)
    if kind == CMD_SET_LINEAR:
        slope_q = int(np.rint(a * float(1 << k[M.K_SLOPE_FRAC_BITS])))
        intercept_q = int(np.rint(b * 64.0))
        if slope_q >= 0:
            M.ck_sp_set_linear(st, k, dbg, slope_q, intercept_q)
    elif kind == CMD_SET_TABLE:
        row = int(a) + 1
        if M.ck_sp_begin(st, k) == 0:
            for j in range(k[M.K_SP_LEN]):
                M.ck_sp_entry(st, k, j, int(tables[row, j]))
            if M.ck_sp_commit(st, k) != 0:
                M.ck_sp_abort(st)
    elif kind == CMD_ENABLE:
        st[M.S_ENABLED] = 1 if a != 0.0 else 0
    elif kind == CMD_SET_INTEGRATOR:
        x = int(np.rint(a / f[F_MV_PER_CODE12] * float(1 << 19)))
        if -k[M.K_INTEG_MAX] <= x <= k[M.K_INTEG_MAX]:
            st[M.S_INTEG] = x
    st[M.S_TX_COUNT] = 0


def int_model_state(k: np.ndarray, slope_mL_per_mmHg: float = 0.8, intercept_mL: float = 100.0,
                    enabled: bool = True) -> np.ndarray:
    """A firmware state after ck_init with the given curve as its power-up curve (both tables
    filled, no fill pending) and the controller enabled or not."""
    dbg = M.new_debug()
    st = M.new_state(k, dbg)
    s_q = int(round(slope_mL_per_mmHg * (1 << int(k[M.K_SLOPE_FRAC_BITS]))))
    i_q = int(round(intercept_mL * 64.0))
    st[M.S_SLOPE] = st[M.S_PENDING_SLOPE] = s_q
    st[M.S_INTERCEPT] = st[M.S_PENDING_INTERCEPT] = i_q
    M.ck_fill_linear(st, k, dbg, int(k[M.K_OFF_SP0]), s_q, i_q)
    M.ck_fill_linear(st, k, dbg, int(k[M.K_OFF_SP1]), s_q, i_q)
    st[M.S_ENABLED] = 1 if enabled else 0
    return st


def int_model_plug_state(k: np.ndarray, fmt: DatapathFormat = DEFAULT_FORMAT, bench: Bench = BENCH,
                         slope_mL_per_mmHg: float = 0.8, intercept_mL: float = 100.0,
                         enabled: bool = True) -> tuple[np.ndarray, np.ndarray]:
    st = int_model_state(k, slope_mL_per_mmHg, intercept_mL, enabled)
    ist = np.zeros(N_JHDR + st.size + k.size, dtype=np.int64)
    ist[J_NST] = st.size
    ist[J_NK] = k.size
    ist[N_JHDR:N_JHDR + st.size] = st
    ist[N_JHDR + st.size:] = k
    f = np.zeros(N_FHDR, dtype=np.float64)
    f[F_MV_PER_CODE12] = bench.converters.dac_full_scale_mV / (1 << fmt.dac_bits)
    f[fc.R_U_mV] = int(k[M.K_CENTRE_CODE]) * f[F_MV_PER_CODE12]
    return ist, f


def int_state_view(ist: np.ndarray) -> np.ndarray:
    """The firmware state array inside an ``int_model_plug`` ist (a view)."""
    return ist[N_JHDR:N_JHDR + int(ist[J_NST])]


# ---- a tick stream without the plant (for the equality checks) ----------------------------
@njit(cache=True)
def run_hybrid_stream(ist, f, tables, adc, volts, ev_tick, ev_kind, ev_abc, out, u_out, rb_out):
    """Tick i on adc[i]/volts[i] after the events with ev_tick == i; out[i] = the record fields
    (ref.int_model.RECORD_FIELDS order) as integers, u_out[i] = u_mV, rb_out[i] = fst[0:8]."""
    e = 0
    for i in range(adc.shape[0]):
        while e < ev_tick.shape[0] and ev_tick[e] <= i:
            event(ist, f, tables, ev_kind[e], ev_abc[e, 0], ev_abc[e, 1], ev_abc[e, 2])
            e += 1
        u = tick(ist, f, tables, adc[i, 0], adc[i, 1], adc[i, 2], volts[i, 0], volts[i, 1], volts[i, 2])
        out[i, M.O_DAC] = ist[I_DAC]
        out[i, M.O_INTEG] = ist[I_INTEG]
        out[i, M.O_V] = ist[I_V_Q]
        out[i, M.O_V_SET] = ist[I_VSET_Q]
        out[i, M.O_E] = ist[I_E_Q]
        out[i, M.O_FLAGS] = ist[I_FLAGS]
        out[i, M.O_P_FLUID] = ist[I_PF_Q]
        out[i, M.O_P_AIR] = ist[I_PA_Q]
        u_out[i] = u
        for j in range(8):
            rb_out[i, j] = f[j]
