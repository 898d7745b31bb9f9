"""The numba integer model of the firmware core: a line-by-line model OF the C.

Holds ``@njit(cache=True)`` versions of every function of
``golden/firmware/src/ck_core.c``, ``ck_setpoint.c``, ``ck_protocol.c`` and
``golden/harness/ck_record.c`` -- same names (``ck_`` prefix kept), same
order, same checks -- operating on one flat ``int64`` state array laid out like
``ck_state_t``, plus ``run_stream`` that runs a whole stimulus in one compiled
call. C semantics are emulated explicitly: every assignment to a C variable
narrows to its type (``_i16``, ``_i32``, ``_u8``, ``_u16``: two's complement,
as on every target), ``>>`` is arithmetic in numba as in C (the firmware uses
it on negative int32_t, implementation-defined but uniform), there is no
division in the core (the ring buffer's ``%`` is of unsigned values, where
floor and truncation agree), and every rounding term is the firmware's
``CK_HALF(n)``.

Constants come ONLY from ``ref.datapath_constants.build_constants(fmt)`` (the
datapath integers and the volume table) and what the caller passes: the
protocol identifiers (``golden.protocol.C_IDENTIFIERS``) and the CRC-8 table the
firmware's ``ck_crc8_table`` holds (``ref`` may not import ``golden``;
``verify.model_runtime`` wires them). They are packed into one ``int64`` array
``k`` (indices ``K_*``), so another ``DatapathFormat`` needs no recompilation.

Also here: ``plug_tick``/``plug_event``/``make_plug_state``, the model as a
``ref.closed_loop`` controller plug (``verify.model_runtime.model_plug``).

Debug mode (``k[K_DEBUG] = 1``): every intermediate whose C type could
overflow records its exact (un-wrapped) min and max and an overflow count in
``dbg[slot]`` (slots ``D_*``, types in ``DBG_SLOTS``).

Never: compute anything the C does not compute, in an order it does not, or
hold a number that is not read from the constant array.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np
from numba import njit

from ref.datapath_constants import DEFAULT_FORMAT, DatapathFormat, build_constants

# ---------------------------------------------------------------------------------------
# Constant array layout: datapath constants (names as in ck_params.h), protocol ids,
# state-array offsets, debug switch, then the volume table from K_VOL_TABLE on.
_DATAPATH_NAMES = (
    "CK_ADC_MAX", "CK_DAC_MAX", "CK_P_CONV_SHIFT", "CK_P_GAIN", "CK_P_OFFSET",
    "CK_VOL_TABLE_SHIFT", "CK_VOL_TABLE_LEN", "CK_SP_TABLE_SHIFT", "CK_SP_TABLE_LEN",
    "CK_V_SET_MIN_Q9_6", "CK_V_SET_MAX_Q9_6", "CK_SLOPE_MAX_Q4_12", "CK_INTERCEPT_MIN_Q9_6",
    "CK_INTERCEPT_MAX_Q9_6", "CK_SLOPE_FRAC_BITS", "CK_KP_Q8_7", "CK_KI_Q0_15", "CK_KI_SHIFT",
    "CK_INTEG_TO_U_SHIFT", "CK_U_FRAC_BITS", "CK_INTEG_MAX_Q12_19", "CK_CENTRE_Q13", "CK_CENTRE_CODE",
    "CK_U_MAX_Q13", "CK_VENT_CODE", "CK_P_AIR_LIMIT_Q9_6", "CK_RX_TIMEOUT_TICKS",
    "CK_DEFAULT_SLOPE_Q4_12", "CK_DEFAULT_INTERCEPT_Q9_6", "CK_ENABLED_AT_INIT", "CK_SP_FILL_PER_TICK",
)
_PROTOCOL_NAMES = (
    "CK_PROTOCOL_VERSION", "CK_SOF", "CK_MAX_PAYLOAD", "CK_TXQ_SIZE", "CK_STATE_LEN", "CK_NAK_FRAME_LEN",
    "CK_ACK_BIT", "CK_NAK",
    "CK_CMD_SET_CURVE", "CK_CMD_SET_ENABLE", "CK_CMD_SET_INTEGRATOR", "CK_CMD_READ_STATE",
    "CK_CMD_TABLE_BEGIN", "CK_CMD_TABLE_ENTRY", "CK_CMD_TABLE_COMMIT", "CK_CMD_TABLE_ABORT",
    "CK_CMD_READ_TABLE_ENTRY",
    "CK_LEN_SET_CURVE", "CK_LEN_SET_ENABLE", "CK_LEN_SET_INTEGRATOR", "CK_LEN_READ_STATE",
    "CK_LEN_TABLE_BEGIN", "CK_LEN_TABLE_ENTRY", "CK_LEN_TABLE_COMMIT", "CK_LEN_TABLE_ABORT",
    "CK_LEN_READ_TABLE_ENTRY",
    "CK_NAK_BAD_CRC", "CK_NAK_BAD_LENGTH", "CK_NAK_UNKNOWN_COMMAND", "CK_NAK_OUT_OF_RANGE",
    "CK_NAK_SEQUENCE_ERROR", "CK_NAK_TABLE_INCOMPLETE", "CK_NAK_TABLE_NOT_MONOTONE", "CK_NAK_TIMEOUT",
    "CK_NAK_OVERFLOW",
    "CK_FLAG_ENABLED", "CK_FLAG_OVERPRESSURE", "CK_FLAG_SAT_HIGH", "CK_FLAG_SAT_LOW", "CK_FLAG_WINDUP_HOLD",
    "CK_FLAG_INTEG_LIMIT", "CK_FLAG_CURVE_SWAPPED", "CK_FLAG_TABLE_LOADING",
    "CK_CURVE_LINEAR", "CK_CURVE_TABLE",
)
_LAYOUT_NAMES = ("K_OFF_SP0", "K_OFF_SP1", "K_OFF_RXBUF", "K_OFF_TXBUF", "K_STATE_LEN", "K_DEBUG", "K_OFF_CRC")
# Sensor supervision: datapath limits, then its protocol ids (flag and fault bits).
_SUPERVISION_NAMES = ("CK_P_CODE_MIN", "CK_P_CODE_MAX", "CK_DEFL_CODE_MIN", "CK_DEFL_CODE_MAX", "CK_STUCK_TICKS",
                      "CK_STUCK_DV_Q9_6")
_SUPERVISION_IDS = ("CK_FLAG_SENSOR_FAULT", "CK_FAULT_RANGE_FLUID", "CK_FAULT_RANGE_AIR", "CK_FAULT_RANGE_DEFL",
                    "CK_FAULT_STUCK_FLUID", "CK_FAULT_STUCK_AIR", "CK_FAULT_STUCK_DEFL", "CK_FAULT_AIR")
K_NAMES: tuple[str, ...] = (_DATAPATH_NAMES + _PROTOCOL_NAMES + _LAYOUT_NAMES + _SUPERVISION_NAMES
                            + _SUPERVISION_IDS)
_K = {name: i for i, name in enumerate(K_NAMES)}
# Module-level integer indices (numba freezes globals as compile-time constants).
(K_ADC_MAX, K_DAC_MAX, K_P_CONV_SHIFT, K_P_GAIN, K_P_OFFSET, K_VOL_SHIFT, K_VOL_LEN, K_SP_SHIFT, K_SP_LEN,
 K_V_SET_MIN, K_V_SET_MAX, K_SLOPE_MAX, K_INTERCEPT_MIN, K_INTERCEPT_MAX, K_SLOPE_FRAC_BITS, K_KP, K_KI,
 K_KI_SHIFT, K_INTEG_TO_U_SHIFT, K_U_FRAC_BITS, K_INTEG_MAX, K_CENTRE_Q13, K_CENTRE_CODE, K_U_MAX_Q13,
 K_VENT_CODE, K_P_AIR_LIMIT, K_RX_TIMEOUT, K_DEFAULT_SLOPE, K_DEFAULT_INTERCEPT, K_ENABLED_AT_INIT,
 K_SP_FILL_PER_TICK) = range(31)
(K_VERSION, K_SOF, K_MAX_PAYLOAD, K_TXQ_SIZE, K_STATE_LEN_BYTES, K_NAK_FRAME_LEN, K_ACK_BIT, K_NAK,
 K_CMD_SET_CURVE, K_CMD_SET_ENABLE, K_CMD_SET_INTEGRATOR, K_CMD_READ_STATE, K_CMD_TABLE_BEGIN,
 K_CMD_TABLE_ENTRY, K_CMD_TABLE_COMMIT, K_CMD_TABLE_ABORT, K_CMD_READ_TABLE_ENTRY,
 K_LEN_SET_CURVE, K_LEN_SET_ENABLE, K_LEN_SET_INTEGRATOR, K_LEN_READ_STATE, K_LEN_TABLE_BEGIN,
 K_LEN_TABLE_ENTRY, K_LEN_TABLE_COMMIT, K_LEN_TABLE_ABORT, K_LEN_READ_TABLE_ENTRY,
 K_NAK_BAD_CRC, K_NAK_BAD_LENGTH, K_NAK_UNKNOWN_COMMAND, K_NAK_OUT_OF_RANGE, K_NAK_SEQUENCE_ERROR,
 K_NAK_TABLE_INCOMPLETE, K_NAK_TABLE_NOT_MONOTONE, K_NAK_TIMEOUT, K_NAK_OVERFLOW,
 K_FLAG_ENABLED, K_FLAG_OVERPRESSURE, K_FLAG_SAT_HIGH, K_FLAG_SAT_LOW, K_FLAG_WINDUP_HOLD,
 K_FLAG_INTEG_LIMIT, K_FLAG_CURVE_SWAPPED, K_FLAG_TABLE_LOADING, K_CURVE_LINEAR, K_CURVE_TABLE) = range(31, 76)
(K_OFF_SP0, K_OFF_SP1, K_OFF_RXBUF, K_OFF_TXBUF, K_STATE_LEN, K_DEBUG, K_OFF_CRC) = range(76, 83)
(K_P_CODE_MIN, K_P_CODE_MAX, K_DEFL_CODE_MIN, K_DEFL_CODE_MAX, K_STUCK_TICKS, K_STUCK_DV,
 K_FLAG_SENSOR_FAULT, K_FAULT_RANGE_FLUID, K_FAULT_RANGE_AIR, K_FAULT_RANGE_DEFL, K_FAULT_STUCK_FLUID,
 K_FAULT_STUCK_AIR, K_FAULT_STUCK_DEFL, K_FAULT_AIR) = range(83, 97)
K_VOL_TABLE = 97  # the volume table from here, then the 256-byte CRC table at k[K_OFF_CRC]
assert len(K_NAMES) == K_VOL_TABLE and all(_K[n] == i for i, n in enumerate(K_NAMES))
assert _K["CK_CURVE_TABLE"] == K_CURVE_TABLE and _K["K_DEBUG"] == K_DEBUG

# ---------------------------------------------------------------------------------------
# State array layout: the scalar fields of ck_state_t in header order, then
# sp_table[0], sp_table[1], rx.buf, tx.buf (offsets in k).
STATE_FIELDS: tuple[str, ...] = (
    "dac", "integ_q12_19", "p_fluid_q9_6", "p_air_q9_6", "v_q9_6", "v_set_q9_6", "e_q9_6", "flags",
    "enabled", "tick", "sp_active", "sp_pending", "sp_pending_kind", "curve_kind", "slope_q4_12",
    "intercept_q9_6", "pending_slope_q4_12", "pending_intercept_q9_6", "filling", "fill_j", "fill_acc",
    "load_open", "load_count", "rx.state", "rx.len", "rx.cmd", "rx.pos", "rx.crc", "rx.age_ticks", "tx.head", "tx.count", "tx_lost",
    "fault", "last_fluid", "last_air", "last_defl", "stuck_fluid", "stuck_air", "stuck_defl", "defl_anchor_q9_6",
    "defl_moved",
)
(S_DAC, S_INTEG, S_P_FLUID, S_P_AIR, S_V, S_V_SET, S_E, S_FLAGS, S_ENABLED, S_TICK, S_SP_ACTIVE, S_SP_PENDING,
 S_SP_PENDING_KIND, S_CURVE_KIND, S_SLOPE, S_INTERCEPT, S_PENDING_SLOPE, S_PENDING_INTERCEPT, S_FILLING,
 S_FILL_J, S_FILL_ACC, S_LOAD_OPEN, S_LOAD_COUNT, S_RX_STATE, S_RX_LEN, S_RX_CMD, S_RX_POS, S_RX_CRC, S_RX_AGE,
 S_TX_HEAD, S_TX_COUNT, S_TX_LOST, S_FAULT, S_LAST_FLUID, S_LAST_AIR, S_LAST_DEFL, S_STUCK_FLUID, S_STUCK_AIR,
 S_STUCK_DEFL, S_DEFL_ANCHOR, S_DEFL_MOVED) = range(41)
N_SCALARS = 41
assert len(STATE_FIELDS) == N_SCALARS

# Parser states (ck_protocol.h; internal to the parser, not shared identifiers).
CK_RX_HUNT, CK_RX_LEN, CK_RX_CMD, CK_RX_PAYLOAD, CK_RX_CRC = 0, 1, 2, 3, 4

# Per-tick vector record fields (ck_record.h order), the model's output columns.
RECORD_FIELDS: tuple[str, ...] = ("dac", "integ_q12_19", "v_q9_6", "v_set_q9_6", "e_q9_6", "flags",
                                  "p_fluid_q9_6", "p_air_q9_6")
(O_DAC, O_INTEG, O_V, O_V_SET, O_E, O_FLAGS, O_P_FLUID, O_P_AIR) = range(8)
N_OUT = 8
RECORD_FIXED_BYTES = 19  # ck_record.h CK_RECORD_FIXED

# Debug range slots: (name, C type of the variable the value is assigned to).
DBG_SLOTS: tuple[tuple[str, str], ...] = (
    ("p_acc", "int32_t"), ("p_q9_6", "int16_t"), ("interp_d", "int32_t"), ("interp_step_acc", "int32_t"),
    ("interp_out", "int16_t"), ("e_q9_6", "int16_t"), ("p_term_q13", "int32_t"), ("inc_acc", "int32_t"),
    ("cand_q12_19", "int32_t"), ("u_cand_q13", "int32_t"), ("u_q13", "int32_t"), ("code_acc", "int32_t"),
    ("fill_acc", "int32_t"), ("fill_sum", "int32_t"),
)
(D_P_ACC, D_P, D_INTERP_D, D_INTERP_ACC, D_INTERP_OUT, D_E, D_P_TERM, D_INC_ACC, D_CAND, D_U_CAND, D_U, D_CODE,
 D_FILL_ACC, D_FILL_SUM) = range(14)
N_DBG = 14
C_TYPE_RANGE = {"int16_t": (-(1 << 15), (1 << 15) - 1), "int32_t": (-(1 << 31), (1 << 31) - 1),
                "uint8_t": (0, 255), "uint16_t": (0, (1 << 16) - 1)}
_DBG_LO = np.array([C_TYPE_RANGE[t][0] for _, t in DBG_SLOTS], dtype=np.int64)
_DBG_HI = np.array([C_TYPE_RANGE[t][1] for _, t in DBG_SLOTS], dtype=np.int64)


# ---------------------------------------------------------------------------------------
# C integer semantics.
@njit(cache=True, _nrt=False, inline="always")
def _i16(x):
    """Narrow to int16_t, two's complement (what every target does)."""
    return ((x + 0x8000) & 0xFFFF) - 0x8000


@njit(cache=True, _nrt=False, inline="always")
def _i32(x):
    """Narrow to int32_t, two's complement."""
    return ((x + 0x80000000) & 0xFFFFFFFF) - 0x80000000


@njit(cache=True, _nrt=False, inline="always")
def _u8(x):
    return x & 0xFF


@njit(cache=True, _nrt=False, inline="always")
def _u16(x):
    return x & 0xFFFF


@njit(cache=True, _nrt=False, inline="always")
def _half(n):
    """CK_HALF(n): half an LSB of a right shift by n."""
    return np.int64(1) << (n - 1)


@njit(cache=True, _nrt=False, inline="always")
def _note(k, dbg, slot, x):
    """Debug mode: record the exact value an intermediate takes, before it narrows."""
    if k[K_DEBUG] != 0:
        if x < dbg[slot, 0]:
            dbg[slot, 0] = x
        if x > dbg[slot, 1]:
            dbg[slot, 1] = x
        if x < dbg[slot, 3] or x > dbg[slot, 4]:
            dbg[slot, 2] += 1


def new_debug() -> np.ndarray:
    """dbg[slot] = (min seen, max seen, overflow count, type min, type max)."""
    d = np.zeros((N_DBG, 5), dtype=np.int64)
    d[:, 0] = np.iinfo(np.int64).max
    d[:, 1] = np.iinfo(np.int64).min
    d[:, 3] = _DBG_LO
    d[:, 4] = _DBG_HI
    return d


# ---------------------------------------------------------------------------------------
# ck_core.c
@njit(cache=True, _nrt=False, inline="always")
def ck_code_to_p_q9_6(k, dbg, code):
    # acc = code * CK_P_GAIN + CK_P_OFFSET: int32_t (ADC code * Q.22 gain + offset with the
    # rounding half-LSB folded in); >> 16 arithmetic; narrow to int16_t Q9.6 mmHg.
    acc = code * k[K_P_GAIN] + k[K_P_OFFSET]
    _note(k, dbg, D_P_ACC, acc)
    acc = _i32(acc)
    p = acc >> k[K_P_CONV_SHIFT]
    _note(k, dbg, D_P, p)
    return _i16(p)


@njit(cache=True, _nrt=False, inline="always")
def ck_interp(k, dbg, lo, hi, frac, shift):
    # d = hi - lo in int32_t; step = (d * frac + CK_HALF(shift)) >> shift (round half up);
    # lo + step narrowed to int16_t.
    d = _i32(hi - lo)
    _note(k, dbg, D_INTERP_D, hi - lo)
    acc = d * frac + _half(shift)
    _note(k, dbg, D_INTERP_ACC, acc)
    step = _i32(acc) >> shift
    out = lo + step
    _note(k, dbg, D_INTERP_OUT, out)
    return _i16(_i32(out))


@njit(cache=True, _nrt=False)
def ck_init(st, k, dbg):
    st[:] = 0
    st[S_DAC] = _u16(k[K_CENTRE_CODE])
    st[S_INTEG] = 0
    st[S_P_FLUID] = 0
    st[S_P_AIR] = 0
    st[S_V] = 0
    st[S_V_SET] = 0
    st[S_E] = 0
    st[S_FLAGS] = 0
    st[S_ENABLED] = _u8(k[K_ENABLED_AT_INIT])
    st[S_TICK] = 0
    st[S_TX_LOST] = 0
    ck_sp_init(st, k, dbg)
    ck_proto_init(st, k)


@njit(cache=True, _nrt=False, inline="always")
def ck_stuck_step(st, k, code, s_last, s_ticks):
    # 1 once the code has been unchanged for CK_STUCK_TICKS ticks (uint8_t counter, saturating).
    if code != st[s_last]:
        st[s_last] = _u16(code)
        st[s_ticks] = 0
        return 0
    if st[s_ticks] < k[K_STUCK_TICKS]:
        st[s_ticks] = _u8(st[s_ticks] + 1)
    return 1 if st[s_ticks] >= k[K_STUCK_TICKS] else 0


@njit(cache=True, _nrt=False, inline="always")
def ck_supervise(st, k, adc_fluid, adc_air, adc_defl, v_set):
    # Range of every code, then frozen codes; the deflection counts as frozen only once the
    # set point has moved CK_STUCK_DV_Q9_6 since its code last changed. Returns CK_FAULT_* bits.
    fault = 0
    if adc_fluid < k[K_P_CODE_MIN] or adc_fluid > k[K_P_CODE_MAX]:
        fault |= k[K_FAULT_RANGE_FLUID]
    if adc_air < k[K_P_CODE_MIN] or adc_air > k[K_P_CODE_MAX]:
        fault |= k[K_FAULT_RANGE_AIR]
    if adc_defl < k[K_DEFL_CODE_MIN] or adc_defl > k[K_DEFL_CODE_MAX]:
        fault |= k[K_FAULT_RANGE_DEFL]
    if ck_stuck_step(st, k, adc_fluid, S_LAST_FLUID, S_STUCK_FLUID):
        fault |= k[K_FAULT_STUCK_FLUID]
    if ck_stuck_step(st, k, adc_air, S_LAST_AIR, S_STUCK_AIR):
        fault |= k[K_FAULT_STUCK_AIR]
    if adc_defl != st[S_LAST_DEFL]:
        st[S_DEFL_ANCHOR] = _i16(v_set)
        st[S_DEFL_MOVED] = 0
    moved = v_set - st[S_DEFL_ANCHOR]
    if moved >= k[K_STUCK_DV] or moved <= -k[K_STUCK_DV]:
        st[S_DEFL_MOVED] = 1
    if ck_stuck_step(st, k, adc_defl, S_LAST_DEFL, S_STUCK_DEFL) and st[S_DEFL_MOVED] != 0:
        fault |= k[K_FAULT_STUCK_DEFL]
    return _u8(fault)


@njit(cache=True, _nrt=False, inline="always")
def ck_tick(st, k, dbg, adc_fluid, adc_air, adc_defl):
    flags = 0

    # 0. curve staging: fill the next entries of a linear curve; a complete (pending)
    #    curve swaps in at this tick boundary and starts from a zero integrator.
    ck_sp_fill_step(st, k, dbg)
    if ck_sp_swap_if_pending(st, k):
        st[S_INTEG] = 0
        flags |= k[K_FLAG_CURVE_SWAPPED]

    # ADC codes above CK_ADC_MAX are clamped (uint16_t inputs).
    adc_fluid = _u16(adc_fluid)
    adc_air = _u16(adc_air)
    adc_defl = _u16(adc_defl)
    if adc_fluid > k[K_ADC_MAX]:
        adc_fluid = k[K_ADC_MAX]
    if adc_air > k[K_ADC_MAX]:
        adc_air = k[K_ADC_MAX]
    if adc_defl > k[K_ADC_MAX]:
        adc_defl = k[K_ADC_MAX]

    # 1. ADC codes -> pressures, mmHg Q9.6 (int16_t), rounded by the offset's half LSB.
    st[S_P_FLUID] = ck_code_to_p_q9_6(k, dbg, adc_fluid)
    st[S_P_AIR] = ck_code_to_p_q9_6(k, dbg, adc_air)

    # 2. deflection -> volume, mL Q9.6: j = c >> S, f = c & (2^S - 1), rounded interpolation.
    sh = k[K_VOL_SHIFT]
    j = adc_defl >> sh
    f = adc_defl & ((1 << sh) - 1)
    st[S_V] = ck_interp(k, dbg, k[K_VOL_TABLE + j], k[K_VOL_TABLE + j + 1], f, sh)

    # 3. set point from the active curve table (int16_t Q9.6), clamped to the operating region.
    v_set = ck_sp_lookup(st, k, dbg, adc_fluid)
    if v_set < k[K_V_SET_MIN]:
        v_set = k[K_V_SET_MIN]
    elif v_set > k[K_V_SET_MAX]:
        v_set = k[K_V_SET_MAX]
    st[S_V_SET] = _i16(v_set)

    # 4. error e = v_set - v, int32_t difference narrowed to int16_t Q9.6 mL.
    e = v_set - st[S_V]
    _note(k, dbg, D_E, e)
    st[S_E] = _i16(_i32(e))

    if st[S_P_AIR] >= k[K_P_AIR_LIMIT]:
        flags |= k[K_FLAG_OVERPRESSURE]
    fault = ck_supervise(st, k, adc_fluid, adc_air, adc_defl, v_set)
    st[S_FAULT] = fault
    if fault != 0:
        flags |= k[K_FLAG_SENSOR_FAULT]

    # 5. output.
    if st[S_ENABLED] == 0:
        st[S_DAC] = _u16(k[K_CENTRE_CODE])  # closed centre, integrator held
    elif st[S_P_AIR] >= k[K_P_AIR_LIMIT] or (fault & k[K_FAULT_AIR]) != 0:
        st[S_DAC] = _u16(k[K_VENT_CODE])  # vent, integrator held: over-pressure or the watch is blind
    elif fault != 0:
        st[S_DAC] = _u16(k[K_CENTRE_CODE])  # volume or set point unknown: closed centre, integrator held
    else:
        # PI, parallel form, DAC codes.
        ee = st[S_E]
        # p_term_q13 = (int32)e_q9_6 * Kp_q8_7: Q.13, exact.
        p = ee * k[K_KP]
        _note(k, dbg, D_P_TERM, p)
        p_term_q13 = _i32(p)
        # inc_q12_19 = (e * Ki_q0_15 + CK_HALF(KI_SHIFT)) >> KI_SHIFT: Q.21 -> Q.19, round half up.
        acc = ee * k[K_KI] + _half(k[K_KI_SHIFT])
        _note(k, dbg, D_INC_ACC, acc)
        inc_q12_19 = _i32(acc) >> k[K_KI_SHIFT]
        # cand = integ + inc: int32_t.
        cand = st[S_INTEG] + inc_q12_19
        _note(k, dbg, D_CAND, cand)
        cand_q12_19 = _i32(cand)
        # u_cand = centre + p_term + round(cand Q.19 -> Q.13): int32_t.
        uc = k[K_CENTRE_Q13] + p_term_q13 + (_i32(cand_q12_19 + _half(k[K_INTEG_TO_U_SHIFT]))
                                             >> k[K_INTEG_TO_U_SHIFT])
        _note(k, dbg, D_U_CAND, uc)
        u_cand_q13 = _i32(uc)

        # Clamping anti-windup: hold while saturated and driven further into saturation.
        if (u_cand_q13 > k[K_U_MAX_Q13] and inc_q12_19 > 0) or (u_cand_q13 < 0 and inc_q12_19 < 0):
            flags |= k[K_FLAG_WINDUP_HOLD]
        elif cand_q12_19 > k[K_INTEG_MAX]:
            st[S_INTEG] = k[K_INTEG_MAX]
            flags |= k[K_FLAG_INTEG_LIMIT]
        elif cand_q12_19 < -k[K_INTEG_MAX]:
            st[S_INTEG] = -k[K_INTEG_MAX]
            flags |= k[K_FLAG_INTEG_LIMIT]
        else:
            st[S_INTEG] = cand_q12_19

        # u = centre + p_term + round(integ Q.19 -> Q.13): int32_t.
        u = k[K_CENTRE_Q13] + p_term_q13 + (_i32(st[S_INTEG] + _half(k[K_INTEG_TO_U_SHIFT]))
                                            >> k[K_INTEG_TO_U_SHIFT])
        _note(k, dbg, D_U, u)
        u_q13 = _i32(u)
        # code = round(u Q.13 -> DAC code), clamped to 0..CK_DAC_MAX.
        ca = u_q13 + _half(k[K_U_FRAC_BITS])
        _note(k, dbg, D_CODE, ca)
        code = _i32(ca) >> k[K_U_FRAC_BITS]
        if code > k[K_DAC_MAX]:
            code = k[K_DAC_MAX]
            flags |= k[K_FLAG_SAT_HIGH]
        elif code < 0:
            code = 0
            flags |= k[K_FLAG_SAT_LOW]
        st[S_DAC] = _u16(code)

    if st[S_ENABLED] != 0:
        flags |= k[K_FLAG_ENABLED]
    if st[S_LOAD_OPEN] != 0:
        flags |= k[K_FLAG_TABLE_LOADING]
    st[S_FLAGS] = _u16(flags)
    st[S_TICK] = _u16(st[S_TICK] + 1)

    # Host link housekeeping: a partial frame older than CK_RX_TIMEOUT_TICKS is dropped.
    ck_proto_tick(st, k)
    return st[S_DAC]


# ---------------------------------------------------------------------------------------
# ck_setpoint.c
@njit(cache=True, _nrt=False, inline="always")
def _sp_off(k, which):
    return k[K_OFF_SP0] if which == 0 else k[K_OFF_SP1]


@njit(cache=True, _nrt=False)
def ck_sat16(x):
    if x > 32767:
        return 32767
    if x < -32768:
        return -32768
    return x


@njit(cache=True, _nrt=False, inline="always")
def ck_linear_entry(k, dbg, acc, slope_q4_12, intercept_q9_6):
    # p = acc >> 16 (int16_t Q9.6, the same integer as tick step 1);
    # dv = (slope_q4_12 * p + CK_HALF(12)) >> 12: int32_t Q.18 -> Q9.6, round half up;
    # T[j] = sat16(intercept + dv).
    p = acc >> k[K_P_CONV_SHIFT]
    _note(k, dbg, D_P, p)
    p_q9_6 = _i16(p)
    a = slope_q4_12 * p_q9_6 + (np.int64(1) << (k[K_SLOPE_FRAC_BITS] - 1))
    _note(k, dbg, D_FILL_ACC, a)
    dv = _i32(a) >> k[K_SLOPE_FRAC_BITS]
    ssum = intercept_q9_6 + dv
    _note(k, dbg, D_FILL_SUM, ssum)
    return ck_sat16(_i32(ssum))


@njit(cache=True, _nrt=False, inline="always")
def _fill_acc_step(k):
    # CK_FILL_ACC_STEP = (int32_t)CK_P_GAIN << CK_SP_TABLE_SHIFT
    return _i32(k[K_P_GAIN] << k[K_SP_SHIFT])


@njit(cache=True, _nrt=False)
def ck_fill_linear(st, k, dbg, off, slope_q4_12, intercept_q9_6):
    """Fill a whole table at once (power-up only); acc steps exactly as the tick's fill."""
    acc = k[K_P_OFFSET]
    n = k[K_SP_LEN]
    for j in range(n):
        st[off + j] = ck_linear_entry(k, dbg, acc, slope_q4_12, intercept_q9_6)
        if j + 1 < n:
            a = acc + _fill_acc_step(k)
            _note(k, dbg, D_P_ACC, a)
            acc = _i32(a)


@njit(cache=True, _nrt=False)
def ck_sp_init(st, k, dbg):
    st[S_SP_ACTIVE] = 0
    st[S_SP_PENDING] = 0
    st[S_SP_PENDING_KIND] = k[K_CURVE_LINEAR]
    st[S_CURVE_KIND] = k[K_CURVE_LINEAR]
    st[S_SLOPE] = _u16(k[K_DEFAULT_SLOPE])
    st[S_INTERCEPT] = _i16(k[K_DEFAULT_INTERCEPT])
    st[S_PENDING_SLOPE] = st[S_SLOPE]
    st[S_PENDING_INTERCEPT] = st[S_INTERCEPT]
    st[S_LOAD_OPEN] = 0
    st[S_LOAD_COUNT] = 0
    st[S_FILL_J] = 0
    st[S_FILLING] = 0
    st[S_FILL_ACC] = k[K_P_OFFSET]
    ck_fill_linear(st, k, dbg, k[K_OFF_SP0], st[S_SLOPE], st[S_INTERCEPT])
    ck_fill_linear(st, k, dbg, k[K_OFF_SP1], st[S_SLOPE], st[S_INTERCEPT])


@njit(cache=True, _nrt=False)
def ck_sp_set_linear(st, k, dbg, slope_q4_12, intercept_q9_6):
    if slope_q4_12 > k[K_SLOPE_MAX] or intercept_q9_6 < k[K_INTERCEPT_MIN] or intercept_q9_6 > k[K_INTERCEPT_MAX]:
        return k[K_NAK_OUT_OF_RANGE]
    if st[S_LOAD_OPEN] != 0:
        return k[K_NAK_SEQUENCE_ERROR]  # staging is busy with a table load
    # Staging is filled by ck_sp_fill_step, CK_SP_FILL_PER_TICK entries per tick;
    # a new curve replaces one still filling or pending (last wins).
    st[S_PENDING_SLOPE] = slope_q4_12
    st[S_PENDING_INTERCEPT] = intercept_q9_6
    st[S_SP_PENDING] = 0
    st[S_FILLING] = 1
    st[S_FILL_J] = 0
    st[S_FILL_ACC] = k[K_P_OFFSET]
    return 0


@njit(cache=True, _nrt=False)
def ck_sp_begin(st, k):
    if st[S_SP_PENDING] != 0 or st[S_FILLING] != 0:
        return k[K_NAK_SEQUENCE_ERROR]  # staging holds a curve about to take effect
    st[S_LOAD_OPEN] = 1  # a BEGIN during a load restarts it
    st[S_LOAD_COUNT] = 0
    return 0


@njit(cache=True, _nrt=False)
def ck_sp_entry(st, k, index, v_q9_6):
    if st[S_LOAD_OPEN] == 0:
        return k[K_NAK_SEQUENCE_ERROR]
    if index >= k[K_SP_LEN] or v_q9_6 < k[K_V_SET_MIN] or v_q9_6 > k[K_V_SET_MAX]:
        return k[K_NAK_OUT_OF_RANGE]
    if index != st[S_LOAD_COUNT]:
        return k[K_NAK_SEQUENCE_ERROR]  # entries arrive in order, each once
    st[_sp_off(k, st[S_SP_ACTIVE] ^ 1) + index] = v_q9_6
    st[S_LOAD_COUNT] = _u8(st[S_LOAD_COUNT] + 1)
    return 0


@njit(cache=True, _nrt=False)
def ck_sp_commit(st, k):
    off = _sp_off(k, st[S_SP_ACTIVE] ^ 1)
    if st[S_LOAD_OPEN] == 0:
        return k[K_NAK_SEQUENCE_ERROR]
    if st[S_LOAD_COUNT] != k[K_SP_LEN]:
        return k[K_NAK_TABLE_INCOMPLETE]  # load stays open
    for j in range(1, k[K_SP_LEN]):
        if st[off + j] < st[off + j - 1]:
            return k[K_NAK_TABLE_NOT_MONOTONE]  # load stays open
    st[S_LOAD_OPEN] = 0
    st[S_LOAD_COUNT] = 0
    st[S_SP_PENDING_KIND] = k[K_CURVE_TABLE]
    st[S_SP_PENDING] = 1
    return 0


@njit(cache=True, _nrt=False)
def ck_sp_abort(st):
    st[S_LOAD_OPEN] = 0
    st[S_LOAD_COUNT] = 0


@njit(cache=True, _nrt=False, inline="always")
def ck_sp_fill_step(st, k, dbg):
    """Tick start: the next CK_SP_FILL_PER_TICK entries of a linear curve; pending when complete."""
    if st[S_FILLING] == 0:
        return
    off = _sp_off(k, st[S_SP_ACTIVE] ^ 1)
    n = k[K_SP_LEN]
    kk = 0
    while kk < k[K_SP_FILL_PER_TICK] and st[S_FILL_J] < n:
        st[off + st[S_FILL_J]] = ck_linear_entry(k, dbg, st[S_FILL_ACC], st[S_PENDING_SLOPE],
                                                 st[S_PENDING_INTERCEPT])
        st[S_FILL_J] = _u8(st[S_FILL_J] + 1)
        if st[S_FILL_J] < n:
            a = st[S_FILL_ACC] + _fill_acc_step(k)
            _note(k, dbg, D_P_ACC, a)
            st[S_FILL_ACC] = _i32(a)
        kk += 1
    if st[S_FILL_J] == n:
        st[S_FILLING] = 0
        st[S_SP_PENDING_KIND] = k[K_CURVE_LINEAR]
        st[S_SP_PENDING] = 1


@njit(cache=True, _nrt=False, inline="always")
def ck_sp_swap_if_pending(st, k):
    if st[S_SP_PENDING] == 0:
        return 0
    st[S_SP_ACTIVE] = st[S_SP_ACTIVE] ^ 1
    st[S_SP_PENDING] = 0
    st[S_CURVE_KIND] = st[S_SP_PENDING_KIND]
    if st[S_CURVE_KIND] == k[K_CURVE_LINEAR]:
        st[S_SLOPE] = st[S_PENDING_SLOPE]
        st[S_INTERCEPT] = st[S_PENDING_INTERCEPT]
    return 1


@njit(cache=True, _nrt=False, inline="always")
def ck_sp_lookup(st, k, dbg, adc_fluid):
    off = _sp_off(k, st[S_SP_ACTIVE])
    sh = k[K_SP_SHIFT]
    j = adc_fluid >> sh
    f = adc_fluid & ((1 << sh) - 1)
    return ck_interp(k, dbg, st[off + j], st[off + j + 1], f, sh)


# ---------------------------------------------------------------------------------------
# ck_protocol.c: reply queue
@njit(cache=True, _nrt=False, inline="always")
def ck_txq_free(st, k):
    return _u8(k[K_TXQ_SIZE] - st[S_TX_COUNT])


@njit(cache=True, _nrt=False)
def ck_txq_put(st, k, byte):
    # Caller has checked the room; head, count < TXQ_SIZE, unsigned: % is plain modulo.
    tail = _u8((st[S_TX_HEAD] + st[S_TX_COUNT]) % k[K_TXQ_SIZE])
    st[k[K_OFF_TXBUF] + tail] = _u8(byte)
    st[S_TX_COUNT] = _u8(st[S_TX_COUNT] + 1)


@njit(cache=True, _nrt=False, inline="always")
def ck_tx_pop(st, k):
    """-1 when the queue is empty, else the byte (C: returns 0/1 and writes *byte)."""
    if st[S_TX_COUNT] == 0:
        return -1
    b = st[k[K_OFF_TXBUF] + st[S_TX_HEAD]]
    st[S_TX_HEAD] = _u8((st[S_TX_HEAD] + 1) % k[K_TXQ_SIZE])
    st[S_TX_COUNT] = _u8(st[S_TX_COUNT] - 1)
    return b


@njit(cache=True, _nrt=False, inline="always")
def ck_crc8_update(k, crc, byte):
    # CRC-8/SMBUS, one table look-up per byte: ck_crc8_table[(uint8_t)(crc ^ byte)].
    return k[k[K_OFF_CRC] + _u8(crc ^ byte)]


@njit(cache=True, _nrt=False)
def ck_frame_begin(st, k, cmd, length):
    ck_txq_put(st, k, k[K_SOF])
    ck_txq_put(st, k, length)
    ck_txq_put(st, k, cmd)
    return ck_crc8_update(k, ck_crc8_update(k, 0, length), cmd)


@njit(cache=True, _nrt=False)
def ck_frame_byte(st, k, crc, byte):
    ck_txq_put(st, k, byte)
    return ck_crc8_update(k, crc, _u8(byte))


@njit(cache=True, _nrt=False)
def ck_frame_u16(st, k, crc, v):
    v = _u16(v)
    crc = ck_frame_byte(st, k, crc, v & 0xFF)
    return ck_frame_byte(st, k, crc, v >> 8)


@njit(cache=True, _nrt=False)
def ck_frame_i16(st, k, crc, v):
    return ck_frame_u16(st, k, crc, _u16(v))  # modulo 2^16


@njit(cache=True, _nrt=False)
def ck_frame_i32(st, k, crc, v):
    u = v & 0xFFFFFFFF  # modulo 2^32
    crc = ck_frame_u16(st, k, crc, u & 0xFFFF)
    return ck_frame_u16(st, k, crc, u >> 16)


@njit(cache=True, _nrt=False)
def ck_frame_end(st, k, crc):
    ck_txq_put(st, k, crc)


@njit(cache=True, _nrt=False)
def ck_lost(st):
    if st[S_TX_LOST] < 255:
        st[S_TX_LOST] = st[S_TX_LOST] + 1


@njit(cache=True, _nrt=False)
def ck_send_nak(st, k, cmd, reason):
    if ck_txq_free(st, k) < k[K_NAK_FRAME_LEN]:
        ck_lost(st)
        return
    crc = ck_frame_begin(st, k, k[K_NAK], 2)
    crc = ck_frame_byte(st, k, crc, cmd)
    crc = ck_frame_byte(st, k, crc, reason)
    ck_frame_end(st, k, crc)


@njit(cache=True, _nrt=False)
def ck_send_ack(st, k, cmd):
    ck_frame_end(st, k, ck_frame_begin(st, k, _u8(cmd | k[K_ACK_BIT]), 0))


# ---------------------------------------------------------------------------------------
# ck_protocol.c: request decoding
@njit(cache=True, _nrt=False)
def ck_rd_u16(st, p):
    return st[p] | (st[p + 1] << 8)


@njit(cache=True, _nrt=False)
def ck_rd_i16(st, p):
    return _i16(ck_rd_u16(st, p))  # two's-complement narrowing


@njit(cache=True, _nrt=False)
def ck_rd_i32(st, p):
    u = st[p] | (st[p + 1] << 8) | (st[p + 2] << 16) | (st[p + 3] << 24)
    return _i32(u)


@njit(cache=True, _nrt=False)
def ck_request_len(k, cmd):
    """Payload length of a request, or 0xFF for an unknown command."""
    if cmd == k[K_CMD_SET_CURVE]:
        return k[K_LEN_SET_CURVE]
    if cmd == k[K_CMD_SET_ENABLE]:
        return k[K_LEN_SET_ENABLE]
    if cmd == k[K_CMD_SET_INTEGRATOR]:
        return k[K_LEN_SET_INTEGRATOR]
    if cmd == k[K_CMD_READ_STATE]:
        return k[K_LEN_READ_STATE]
    if cmd == k[K_CMD_TABLE_BEGIN]:
        return k[K_LEN_TABLE_BEGIN]
    if cmd == k[K_CMD_TABLE_ENTRY]:
        return k[K_LEN_TABLE_ENTRY]
    if cmd == k[K_CMD_TABLE_COMMIT]:
        return k[K_LEN_TABLE_COMMIT]
    if cmd == k[K_CMD_TABLE_ABORT]:
        return k[K_LEN_TABLE_ABORT]
    if cmd == k[K_CMD_READ_TABLE_ENTRY]:
        return k[K_LEN_READ_TABLE_ENTRY]
    return 0xFF


@njit(cache=True, _nrt=False)
def ck_reply_frame_len(k, cmd):
    """Whole reply frame length of a successful request."""
    if cmd == k[K_CMD_READ_STATE]:
        return _u8(4 + k[K_STATE_LEN_BYTES])
    if cmd == k[K_CMD_TABLE_ENTRY]:
        return 5
    if cmd == k[K_CMD_READ_TABLE_ENTRY]:
        return 7
    return 4


@njit(cache=True, _nrt=False)
def ck_reply_state(st, k):
    crc = ck_frame_begin(st, k, _u8(k[K_CMD_READ_STATE] | k[K_ACK_BIT]), k[K_STATE_LEN_BYTES])
    crc = ck_frame_u16(st, k, crc, st[S_TICK])
    crc = ck_frame_u16(st, k, crc, st[S_DAC])
    crc = ck_frame_i32(st, k, crc, st[S_INTEG])
    crc = ck_frame_i16(st, k, crc, st[S_V])
    crc = ck_frame_i16(st, k, crc, st[S_V_SET])
    crc = ck_frame_i16(st, k, crc, st[S_E])
    crc = ck_frame_i16(st, k, crc, st[S_P_FLUID])
    crc = ck_frame_i16(st, k, crc, st[S_P_AIR])
    crc = ck_frame_u16(st, k, crc, st[S_FLAGS])
    crc = ck_frame_byte(st, k, crc, st[S_FAULT])
    crc = ck_frame_byte(st, k, crc, st[S_LOAD_COUNT])
    crc = ck_frame_byte(st, k, crc, st[S_TX_LOST])
    crc = ck_frame_byte(st, k, crc, st[S_CURVE_KIND])
    crc = ck_frame_u16(st, k, crc, st[S_SLOPE])
    crc = ck_frame_i16(st, k, crc, st[S_INTERCEPT])
    crc = ck_frame_byte(st, k, crc, k[K_VERSION])
    ck_frame_end(st, k, crc)


@njit(cache=True, _nrt=False)
def ck_dispatch(st, k, dbg):
    """A frame with a good CRC: check (unknown, length, room), execute, reply."""
    cmd = st[S_RX_CMD]
    p = k[K_OFF_RXBUF]
    want = ck_request_len(k, cmd)
    need = ck_reply_frame_len(k, cmd)
    reason = 0

    if want == 0xFF:
        ck_send_nak(st, k, cmd, k[K_NAK_UNKNOWN_COMMAND])
        return
    if st[S_RX_LEN] != want:
        ck_send_nak(st, k, cmd, k[K_NAK_BAD_LENGTH])
        return
    if need < k[K_NAK_FRAME_LEN]:
        need = k[K_NAK_FRAME_LEN]  # room for whichever reply the command ends in
    if ck_txq_free(st, k) < need:
        ck_send_nak(st, k, cmd, k[K_NAK_OVERFLOW])  # not executed
        return

    if cmd == k[K_CMD_SET_CURVE]:
        reason = ck_sp_set_linear(st, k, dbg, ck_rd_u16(st, p), ck_rd_i16(st, p + 2))
    elif cmd == k[K_CMD_SET_ENABLE]:
        if st[p] > 1:
            reason = k[K_NAK_OUT_OF_RANGE]
        else:
            st[S_ENABLED] = st[p]
    elif cmd == k[K_CMD_SET_INTEGRATOR]:
        x = ck_rd_i32(st, p)
        if x > k[K_INTEG_MAX] or x < -k[K_INTEG_MAX]:
            reason = k[K_NAK_OUT_OF_RANGE]
        else:
            st[S_INTEG] = x  # takes effect in the next tick (zeroed there if a curve swaps in)
    elif cmd == k[K_CMD_READ_STATE]:
        ck_reply_state(st, k)
        return
    elif cmd == k[K_CMD_TABLE_BEGIN]:
        reason = ck_sp_begin(st, k)
    elif cmd == k[K_CMD_TABLE_ENTRY]:
        reason = ck_sp_entry(st, k, st[p], ck_rd_i16(st, p + 1))
        if reason == 0:
            crc = ck_frame_begin(st, k, _u8(cmd | k[K_ACK_BIT]), 1)
            ck_frame_end(st, k, ck_frame_byte(st, k, crc, st[p]))
            return
    elif cmd == k[K_CMD_TABLE_COMMIT]:
        reason = ck_sp_commit(st, k)
    elif cmd == k[K_CMD_TABLE_ABORT]:
        ck_sp_abort(st)
    elif cmd == k[K_CMD_READ_TABLE_ENTRY]:
        if st[p] >= k[K_SP_LEN]:
            reason = k[K_NAK_OUT_OF_RANGE]
        else:
            crc = ck_frame_begin(st, k, _u8(cmd | k[K_ACK_BIT]), 3)
            crc = ck_frame_byte(st, k, crc, st[p])
            crc = ck_frame_i16(st, k, crc, st[_sp_off(k, st[S_SP_ACTIVE]) + st[p]])
            ck_frame_end(st, k, crc)
            return
    if reason != 0:
        ck_send_nak(st, k, cmd, reason)
    else:
        ck_send_ack(st, k, cmd)


# ---------------------------------------------------------------------------------------
# ck_protocol.c: parser
@njit(cache=True, _nrt=False)
def ck_proto_init(st, k):
    st[S_RX_STATE] = CK_RX_HUNT
    st[S_RX_LEN] = 0
    st[S_RX_CMD] = 0
    st[S_RX_POS] = 0
    st[S_RX_CRC] = 0
    st[S_RX_AGE] = 0
    st[S_TX_HEAD] = 0
    st[S_TX_COUNT] = 0


@njit(cache=True, _nrt=False)
def ck_rx_byte(st, k, dbg, byte):
    byte = _u8(byte)
    state = st[S_RX_STATE]
    if state == CK_RX_HUNT:
        if byte == k[K_SOF]:
            st[S_RX_STATE] = CK_RX_LEN
            st[S_RX_AGE] = 0
        # anything else between frames is dropped silently
    elif state == CK_RX_LEN:
        if byte > k[K_MAX_PAYLOAD]:
            st[S_RX_STATE] = CK_RX_HUNT
            ck_send_nak(st, k, 0, k[K_NAK_BAD_LENGTH])  # command not yet known
        else:
            st[S_RX_LEN] = byte
            st[S_RX_CRC] = ck_crc8_update(k, 0, byte)
            st[S_RX_STATE] = CK_RX_CMD
    elif state == CK_RX_CMD:
        st[S_RX_CMD] = byte
        st[S_RX_CRC] = ck_crc8_update(k, st[S_RX_CRC], byte)
        st[S_RX_POS] = 0
        st[S_RX_STATE] = CK_RX_PAYLOAD if st[S_RX_LEN] != 0 else CK_RX_CRC
    elif state == CK_RX_PAYLOAD:
        st[k[K_OFF_RXBUF] + st[S_RX_POS]] = byte
        st[S_RX_POS] = _u8(st[S_RX_POS] + 1)
        st[S_RX_CRC] = ck_crc8_update(k, st[S_RX_CRC], byte)
        if st[S_RX_POS] == st[S_RX_LEN]:
            st[S_RX_STATE] = CK_RX_CRC
    else:  # CK_RX_CRC
        st[S_RX_STATE] = CK_RX_HUNT
        if byte != st[S_RX_CRC]:
            ck_send_nak(st, k, st[S_RX_CMD], k[K_NAK_BAD_CRC])
        else:
            ck_dispatch(st, k, dbg)


@njit(cache=True, _nrt=False, inline="always")
def ck_proto_tick(st, k):
    if st[S_RX_STATE] == CK_RX_HUNT:
        return
    st[S_RX_AGE] = _u8(st[S_RX_AGE] + 1)
    if st[S_RX_AGE] >= k[K_RX_TIMEOUT]:
        # The command byte is known once the parser is past CK_RX_CMD.
        cmd = st[S_RX_CMD] if st[S_RX_STATE] > CK_RX_CMD else 0
        st[S_RX_STATE] = CK_RX_HUNT
        ck_send_nak(st, k, cmd, k[K_NAK_TIMEOUT])


# ---------------------------------------------------------------------------------------
# ck_record.c and the harness loop
@njit(cache=True, _nrt=False, inline="always")
def ck_record_outputs(st, out, i):
    """The fixed part of the tick's record (ck_record_encode's field order)."""
    out[i, O_DAC] = st[S_DAC]
    out[i, O_INTEG] = st[S_INTEG]
    out[i, O_V] = st[S_V]
    out[i, O_V_SET] = st[S_V_SET]
    out[i, O_E] = st[S_E]
    out[i, O_FLAGS] = st[S_FLAGS]
    out[i, O_P_FLUID] = st[S_P_FLUID]
    out[i, O_P_AIR] = st[S_P_AIR]


@njit(cache=True, _nrt=False)
def run_stream_into(st, k, dbg, adc, frame_bytes, frame_offsets, i0, out, rep, rep_off):
    """Ticks i0.. of a stimulus, as a target main runs them: per tick i feed the host bytes
    frame_bytes[frame_offsets[i]:frame_offsets[i+1]] (delivered before the tick), ck_tick(adc[i]),
    write the record's outputs to out[i] (RECORD_FIELDS order) and pop every pending reply
    byte into rep (ck_record_encode), rep_off[i+1] = bytes so far. Stops before a tick whose
    replies might not fit rep (a tick queues at most CK_TXQ_SIZE bytes); returns the next
    tick index (== n when done). ``st`` is advanced in place; allocation-free (no NRT)."""
    n = adc.shape[0]
    cap = rep.shape[0]
    nrep = rep_off[i0]
    room = k[K_TXQ_SIZE]
    for i in range(i0, n):
        if nrep + room > cap:
            return i
        for b in range(frame_offsets[i], frame_offsets[i + 1]):
            ck_rx_byte(st, k, dbg, np.int64(frame_bytes[b]))
        ck_tick(st, k, dbg, np.int64(adc[i, 0]), np.int64(adc[i, 1]), np.int64(adc[i, 2]))
        ck_record_outputs(st, out, i)
        while st[S_TX_COUNT] > 0:
            rep[nrep] = ck_tx_pop(st, k)
            nrep += 1
        rep_off[i + 1] = nrep
    return n


def run_stream(st: np.ndarray, k: np.ndarray, dbg: np.ndarray, adc: np.ndarray, frame_bytes: np.ndarray,
               frame_offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A whole stimulus in (essentially) one compiled call: (out[n, 8] int32 in RECORD_FIELDS
    order, reply_bytes uint8, reply_offsets[n+1] int64). ``st`` is advanced in place."""
    adc = np.ascontiguousarray(adc, dtype=np.int64)
    frame_bytes = np.ascontiguousarray(frame_bytes, dtype=np.uint8)
    frame_offsets = np.ascontiguousarray(frame_offsets, dtype=np.int64)
    n = adc.shape[0]
    if adc.ndim != 2 or adc.shape[1] != 3 or frame_offsets.shape != (n + 1,):
        raise ValueError(f"run_stream: adc must be [n, 3] and frame_offsets [n+1]; got {adc.shape}, "
                         f"{frame_offsets.shape}")
    out = np.empty((n, N_OUT), dtype=np.int32)
    # Replies are bounded by a few bytes per host byte (a 4-byte READ_STATE -> 31 bytes);
    # the loop stops and we grow the buffer if that guess is short.
    rep = np.empty(8 * frame_bytes.size + 2 * int(k[K_TXQ_SIZE]) + 64, dtype=np.uint8)
    rep_off = np.zeros(n + 1, dtype=np.int64)
    i = 0
    while True:
        i = run_stream_into(st, k, dbg, adc, frame_bytes, frame_offsets, i, out, rep, rep_off)
        if i >= n:
            break
        bigger = np.empty(2 * rep.size, dtype=np.uint8)
        bigger[:rep.size] = rep
        rep = bigger
    return out, rep[:rep_off[n]].copy(), rep_off


@njit(cache=True, _nrt=False)
def run_outputs_only(st, k, dbg, adc, out):
    """Datapath-only hot loop (no host bytes): ticks adc[i] and writes out[i]; replies dropped.
    For the closed-loop plug-in and the throughput benchmark's pure-datapath figure."""
    for i in range(adc.shape[0]):
        ck_tick(st, k, dbg, np.int64(adc[i, 0]), np.int64(adc[i, 1]), np.int64(adc[i, 2]))
        ck_record_outputs(st, out, i)
        st[S_TX_COUNT] = 0


# ---------------------------------------------------------------------------------------
# Python-side construction.
def build_model_constants(proto_ids: Mapping[str, int], crc8_table: "np.ndarray | list[int]",
                          fmt: DatapathFormat = DEFAULT_FORMAT, debug: bool = False) -> np.ndarray:
    """The constant array k for one format: datapath integers from build_constants(fmt),
    protocol ids from ``proto_ids`` (name -> value, as golden.protocol.C_IDENTIFIERS),
    the state layout, the debug switch, then the volume table and ``crc8_table`` (the 256 bytes
    the firmware's ck_crc8_table holds; generated from golden.protocol.crc8 by the caller)."""
    c = build_constants(fmt).as_dict()
    missing = ([n for n in _DATAPATH_NAMES + _SUPERVISION_NAMES if n not in c]
               + [n for n in _PROTOCOL_NAMES + _SUPERVISION_IDS if n not in proto_ids])
    if missing:
        raise KeyError(f"constants missing for the model: {missing}")
    vol = np.asarray(build_constants(fmt).vol_table_q9_6, dtype=np.int64)
    crc = np.asarray(crc8_table, dtype=np.int64)
    if crc.shape != (256,) or crc.min() < 0 or crc.max() > 255:
        raise ValueError("crc8_table must be 256 byte values")
    k = np.zeros(K_VOL_TABLE + vol.size + 256, dtype=np.int64)
    for n in _DATAPATH_NAMES:
        k[_K[n]] = int(c[n])
    for n in _PROTOCOL_NAMES + _SUPERVISION_IDS:
        k[_K[n]] = int(proto_ids[n])
    for n in _SUPERVISION_NAMES:
        k[_K[n]] = int(c[n])
    sp_len = int(c["CK_SP_TABLE_LEN"])
    k[K_OFF_SP0] = N_SCALARS
    k[K_OFF_SP1] = N_SCALARS + sp_len
    k[K_OFF_RXBUF] = N_SCALARS + 2 * sp_len
    k[K_OFF_TXBUF] = k[K_OFF_RXBUF] + int(proto_ids["CK_MAX_PAYLOAD"])
    k[K_STATE_LEN] = k[K_OFF_TXBUF] + int(proto_ids["CK_TXQ_SIZE"])
    k[K_DEBUG] = 1 if debug else 0
    k[K_VOL_TABLE:K_VOL_TABLE + vol.size] = vol
    k[K_OFF_CRC] = K_VOL_TABLE + vol.size
    k[int(k[K_OFF_CRC]):] = crc
    return k


def new_state(k: np.ndarray, dbg: np.ndarray | None = None) -> np.ndarray:
    """A state array after ck_init."""
    st = np.zeros(int(k[K_STATE_LEN]), dtype=np.int64)
    ck_init(st, k, new_debug() if dbg is None else dbg)
    return st


def state_dict(st: np.ndarray, k: np.ndarray) -> dict[str, object]:
    """The state as named fields (for printing a mismatch's context)."""
    d: dict[str, object] = {name: int(st[i]) for i, name in enumerate(STATE_FIELDS)}
    sp = int(k[K_SP_LEN])
    d["sp_table[0]"] = st[k[K_OFF_SP0]:k[K_OFF_SP0] + sp].tolist()
    d["sp_table[1]"] = st[k[K_OFF_SP1]:k[K_OFF_SP1] + sp].tolist()
    return d


@dataclass
class StreamResult:
    """What run_stream returns, with names: outputs per tick and the reply bytes of each tick."""

    out: np.ndarray  # int32 [n, 8], RECORD_FIELDS order
    reply_bytes: np.ndarray  # uint8
    reply_offsets: np.ndarray  # int64 [n+1]

    def field(self, name: str) -> np.ndarray:
        return self.out[:, RECORD_FIELDS.index(name)]

    def replies(self, i: int) -> bytes:
        return bytes(self.reply_bytes[self.reply_offsets[i]:self.reply_offsets[i + 1]])


class IntModel:
    """Convenience wrapper: one firmware instance (state + constants) for Python callers."""

    def __init__(self, proto_ids: Mapping[str, int], crc8_table, fmt: DatapathFormat = DEFAULT_FORMAT,
                 debug: bool = False) -> None:
        self.fmt = fmt
        self.k = build_model_constants(proto_ids, crc8_table, fmt, debug)
        self.dbg = new_debug()
        self.st = new_state(self.k, self.dbg)

    def reset(self) -> None:
        ck_init(self.st, self.k, self.dbg)

    def tick(self, adc_fluid: int, adc_air: int, adc_defl: int) -> int:
        return int(ck_tick(self.st, self.k, self.dbg, int(adc_fluid), int(adc_air), int(adc_defl)))

    def rx(self, data: bytes) -> None:
        for b in data:
            ck_rx_byte(self.st, self.k, self.dbg, int(b))

    def pop_replies(self) -> bytes:
        out = bytearray()
        while True:
            b = int(ck_tx_pop(self.st, self.k))
            if b < 0:
                return bytes(out)
            out.append(b)

    def run(self, adc: np.ndarray, frame_bytes: np.ndarray | None = None,
            frame_offsets: np.ndarray | None = None) -> StreamResult:
        adc = np.ascontiguousarray(adc, dtype=np.int64)
        n = adc.shape[0]
        if frame_bytes is None:
            frame_bytes = np.zeros(0, dtype=np.uint8)
            frame_offsets = np.zeros(n + 1, dtype=np.int64)
        out, rep, off = run_stream(self.st, self.k, self.dbg, adc, frame_bytes, frame_offsets)
        return StreamResult(out, rep, off)

    def get(self, name: str) -> int:
        return int(self.st[STATE_FIELDS.index(name)])

    def sp_table(self, which: str = "active") -> np.ndarray:
        a = self.get("sp_active")
        idx = a if which == "active" else a ^ 1
        off = int(self.k[K_OFF_SP0 if idx == 0 else K_OFF_SP1])
        return self.st[off:off + int(self.k[K_SP_LEN])].copy()

    def vol_table(self) -> np.ndarray:
        return self.k[K_VOL_TABLE:int(self.k[K_OFF_CRC])].copy()


# ---------------------------------------------------------------------------------------
# Record encoding (ck_record.c) and stateless sweeps.
@njit(cache=True, _nrt=False)
def ck_record_encode_into(out, rep, rep_off, buf):
    """The record stream ck_record_encode writes, from run_stream's outputs; returns its length.
    Per tick, little-endian: u16 dac, i32 integ, i16 v, v_set, e, u16 flags, i16 p_fluid, p_air,
    u8 n, n reply bytes."""
    at = 0
    for i in range(out.shape[0]):
        dac = out[i, O_DAC] & 0xFFFF
        integ = out[i, O_INTEG] & 0xFFFFFFFF
        buf[at] = dac & 0xFF
        buf[at + 1] = dac >> 8
        for b in range(4):
            buf[at + 2 + b] = (integ >> (8 * b)) & 0xFF
        at += 6
        for f in (O_V, O_V_SET, O_E):
            v = out[i, f] & 0xFFFF
            buf[at] = v & 0xFF
            buf[at + 1] = v >> 8
            at += 2
        fl = out[i, O_FLAGS] & 0xFFFF
        buf[at] = fl & 0xFF
        buf[at + 1] = fl >> 8
        at += 2
        for f in (O_P_FLUID, O_P_AIR):
            v = out[i, f] & 0xFFFF
            buf[at] = v & 0xFF
            buf[at + 1] = v >> 8
            at += 2
        a, b = rep_off[i], rep_off[i + 1]
        buf[at] = (b - a) & 0xFF
        at += 1
        for j in range(a, b):
            buf[at] = rep[j]
            at += 1
    return at


def encode_records(out: np.ndarray, rep: np.ndarray, rep_off: np.ndarray) -> bytes:
    """run_stream's result as the byte stream ck_record_encode would have written."""
    n = out.shape[0]
    buf = np.empty(RECORD_FIXED_BYTES * n + int(rep_off[-1]), dtype=np.uint8)
    m = ck_record_encode_into(out, rep, rep_off, buf)
    return buf[:m].tobytes()


@njit(cache=True, _nrt=False, nogil=True)
def sweep_into(tmpl, k, dbg, adc, integ, out, scratch):
    """Per row i: copy the template state, set the integrator, one tick on adc[i]; out[i] the
    record's outputs (the model's side of verify.c_ffi.CFirmware.sweep). ``scratch`` is one state.
    Releases the GIL, so callers may run chunks on several threads."""
    for i in range(adc.shape[0]):
        for j in range(tmpl.shape[0]):
            scratch[j] = tmpl[j]
        scratch[S_INTEG] = integ[i]
        ck_tick(scratch, k, dbg, np.int64(adc[i, 0]), np.int64(adc[i, 1]), np.int64(adc[i, 2]))
        ck_record_outputs(scratch, out, i)


# ---------------------------------------------------------------------------------------
# Closed-loop plug-in (ref.closed_loop ControllerPlug contract): the firmware core as the
# loop's controller. ist = [offset of st, k..., st..., dbg...]; host commands call the same
# ck_sp_* / field writes ck_dispatch makes after a frame is parsed (no frame bytes).
@njit(cache=True)
def _plug_views(ist):
    ks = ist[0]
    kl = ist[1]
    k = ist[2:2 + kl]
    sl = k[K_STATE_LEN]
    st = ist[ks:ks + sl]
    dbg = ist[ks + sl:ks + sl + N_DBG * 5].reshape((N_DBG, 5))
    return k, st, dbg


@njit(cache=True)
def plug_tick(ist, fst, tables, adc0, adc1, adc2, volts0, volts1, volts2):
    """One firmware tick on the ADC codes; read-back in fst[0:8] in physical units; returns u_mV."""
    k, st, dbg = _plug_views(ist)
    ck_tick(st, k, dbg, np.int64(adc0), np.int64(adc1), np.int64(adc2))
    st[S_TX_COUNT] = 0  # no host link in the loop: replies are dropped
    lsb = fst[8]  # 2^-v_frac_bits
    mv_per_code = fst[9]
    fst[0] = st[S_INTEG] / 524288.0 * mv_per_code
    fst[1] = st[S_P_FLUID] * lsb
    fst[2] = st[S_P_AIR] * lsb
    fst[3] = st[S_V] * lsb
    fst[4] = st[S_V_SET] * lsb
    fst[5] = st[S_E] * lsb
    u = st[S_DAC] * mv_per_code
    fst[6] = u
    if st[S_ENABLED] == 0:
        fst[7] = 0.0
    elif st[S_P_AIR] >= k[K_P_AIR_LIMIT]:
        fst[7] = 2.0
    else:
        fst[7] = 1.0
    return u


@njit(cache=True)
def plug_event(ist, fst, tables, kind, a, b, c):
    """Host commands of ref.host_commands (kinds in fst[10:14]: linear, table, enable, integrator)."""
    k, st, dbg = _plug_views(ist)
    if kind == fst[10]:  # CMD_SET_LINEAR: a mL/mmHg, b mL -> Q4.12, Q9.6 as the host encodes them
        ck_sp_set_linear(st, k, dbg, np.int64(np.round(a * 4096.0)), np.int64(np.round(b * 64.0)))
    elif kind == fst[11]:  # CMD_SET_TABLE: row a of the dense V(P) tables over [b, c] mmHg
        row = int(a)
        n = tables.shape[1]
        if ck_sp_begin(st, k) == 0:
            for j in range(k[K_SP_LEN]):
                p = ck_code_to_p_q9_6(k, dbg, j << k[K_SP_SHIFT]) / 64.0
                x = (p - b) / (c - b) * (n - 1)
                if x <= 0.0:
                    v = tables[row, 0]
                elif x >= n - 1:
                    v = tables[row, n - 1]
                else:
                    i0 = int(x)
                    v = tables[row, i0] + (x - i0) * (tables[row, i0 + 1] - tables[row, i0])
                q = min(max(np.int64(np.round(v * 64.0)), k[K_V_SET_MIN]), k[K_V_SET_MAX])
                ck_sp_entry(st, k, j, q)
            if ck_sp_commit(st, k) != 0:
                ck_sp_abort(st)
    elif kind == fst[12]:  # CMD_ENABLE
        st[S_ENABLED] = 1 if a != 0.0 else 0
    elif kind == fst[13]:  # CMD_SET_INTEGRATOR, mV
        x = np.int64(np.round(a / fst[9] * 524288.0))
        if -k[K_INTEG_MAX] <= x <= k[K_INTEG_MAX]:
            st[S_INTEG] = x


def make_plug_state(k: np.ndarray, enabled: bool, slope_q4_12: int, intercept_q9_6: int,
                    mv_per_code: float, cmd_kinds: tuple[int, int, int, int],
                    v_lsb: float) -> tuple[np.ndarray, np.ndarray]:
    """(ist, fst) for plug_tick/plug_event: a fresh firmware state with the curve already active."""
    dbg = new_debug()
    st = new_state(k, dbg)
    st[S_ENABLED] = 1 if enabled else 0
    if (slope_q4_12, intercept_q9_6) != (int(st[S_SLOPE]), int(st[S_INTERCEPT])):
        if ck_sp_set_linear(st, k, dbg, int(slope_q4_12), int(intercept_q9_6)) != 0:
            raise ValueError(f"curve out of range: slope_q4_12 {slope_q4_12}, intercept_q9_6 {intercept_q9_6}")
        while not ck_sp_swap_if_pending(st, k):  # the firmware's own fill, before the first tick
            ck_sp_fill_step(st, k, dbg)
    ks = 2 + k.size
    ist = np.concatenate([np.array([ks, k.size], dtype=np.int64), k, st, dbg.ravel()])
    fst = np.zeros(16, dtype=np.float64)
    fst[8] = v_lsb
    fst[9] = mv_per_code
    fst[10:14] = cmd_kinds
    return ist, fst
