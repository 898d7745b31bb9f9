/* ck_core.c: init and the 500 Hz tick, step for step as docs/datapath.md.
 *
 * Formats, ranges and the overflow argument of every variable: FORMATS.md.
 * Implementation-defined behaviour used (the same on gcc, clang, avr-gcc,
 * SDCC and XC8): `>>` of a negative int32_t is arithmetic, and an explicit
 * narrowing cast to a signed type keeps the low bits (two's complement).
 * "round" = add half an LSB, then shift (round half towards +infinity).
 * Never: floating point, a product of two 16-bit values without a cast to
 * int32_t first, or hardware access.
 */
#include "ck_core.h"
#include "ck_protocol.h"

/* Half an LSB of a right shift by n, as int32_t. */
#define CK_HALF(n) ((int32_t)1 << ((n) - 1))

void ck_init(ck_state_t *s)
{
    s->dac = (uint16_t)CK_CENTRE_CODE;
    s->integ_q12_19 = 0;
    s->p_fluid_q9_6 = 0;
    s->p_air_q9_6 = 0;
    s->v_q9_6 = 0;
    s->v_set_q9_6 = 0;
    s->e_q9_6 = 0;
    s->flags = 0;
    s->enabled = (uint8_t)CK_ENABLED_AT_INIT;
    s->tick = 0;
    s->tx_lost = 0;
    s->fault = 0;
    s->last_fluid = 0;
    s->last_air = 0;
    s->last_defl = 0;
    s->stuck_fluid = 0;
    s->stuck_air = 0;
    s->stuck_defl = 0;
    s->defl_anchor_q9_6 = 0;
    s->defl_moved = 0;
    ck_sp_init(s);
    ck_proto_init(s);
}

int16_t ck_code_to_p_q9_6(uint16_t code)
{
    /* (code * CK_P_GAIN + CK_P_OFFSET) >> 16: the product is int32_t (code <= 1024:
     * < 2^31, checked by golden/header.py); arithmetic >> of a negative sum (codes
     * below 0.5 V); the result is within -2058..18648 and narrows without loss. */
    int32_t acc = (int32_t)code * CK_P_GAIN + CK_P_OFFSET;
    return (int16_t)(acc >> CK_P_CONV_SHIFT);
}

int16_t ck_interp(int16_t lo, int16_t hi, uint16_t frac, uint8_t shift)
{
    /* lo + round((hi - lo) * frac / 2^shift); the difference is formed in int32_t
     * (two int16_t can differ by up to 65535), the product d * frac < 2^31, the
     * shift of a negative product is arithmetic, and the sum lies between lo and
     * hi (frac < 2^shift), so the narrowing keeps the value. */
    int32_t d = (int32_t)hi - (int32_t)lo;
    int32_t step = (d * (int32_t)frac + CK_HALF(shift)) >> shift;
    return (int16_t)((int32_t)lo + step);
}

/* One channel's frozen-code counter: 1 once the code has been unchanged for
 * CK_STUCK_TICKS ticks (CK_STUCK_TICKS <= 255, checked by golden/header.py). */
static uint8_t ck_stuck_step(uint16_t code, uint16_t *last, uint8_t *ticks)
{
    if (code != *last) {
        *last = code;
        *ticks = 0;
        return 0u;
    }
    if (*ticks < (uint8_t)CK_STUCK_TICKS) {
        *ticks = (uint8_t)(*ticks + 1u);
    }
    return (uint8_t)(*ticks >= (uint8_t)CK_STUCK_TICKS);
}

/* Sensor supervision (CHOICE, ref/datapath_constants.py): every code against its
 * channel's electrical range, and every code against freezing. A still membrane may
 * hold its deflection code (its noise is 0.2 LSB), so the deflection counts as frozen
 * only once the set point has moved CK_STUCK_DV_Q9_6 since the code last changed.
 * Returns the CK_FAULT_* bits of this tick; v_set is this tick's set point. */
static uint8_t ck_supervise(ck_state_t *s, uint16_t adc_fluid, uint16_t adc_air, uint16_t adc_defl,
                            int32_t v_set)
{
    uint8_t fault = 0;
    int32_t moved;

    if (adc_fluid < (uint16_t)CK_P_CODE_MIN || adc_fluid > (uint16_t)CK_P_CODE_MAX) {
        fault |= (uint8_t)CK_FAULT_RANGE_FLUID;
    }
    if (adc_air < (uint16_t)CK_P_CODE_MIN || adc_air > (uint16_t)CK_P_CODE_MAX) {
        fault |= (uint8_t)CK_FAULT_RANGE_AIR;
    }
    if (adc_defl < (uint16_t)CK_DEFL_CODE_MIN || adc_defl > (uint16_t)CK_DEFL_CODE_MAX) {
        fault |= (uint8_t)CK_FAULT_RANGE_DEFL;
    }
    if (ck_stuck_step(adc_fluid, &s->last_fluid, &s->stuck_fluid)) {
        fault |= (uint8_t)CK_FAULT_STUCK_FLUID;
    }
    if (ck_stuck_step(adc_air, &s->last_air, &s->stuck_air)) {
        fault |= (uint8_t)CK_FAULT_STUCK_AIR;
    }
    if (adc_defl != s->last_defl) {
        s->defl_anchor_q9_6 = (int16_t)v_set; /* v_set is clamped to 50..300 mL: fits */
        s->defl_moved = 0;
    }
    /* both Q9.6 in 50..300 mL: the int32_t difference is exact */
    moved = v_set - (int32_t)s->defl_anchor_q9_6;
    if (moved >= CK_STUCK_DV_Q9_6 || moved <= -CK_STUCK_DV_Q9_6) {
        s->defl_moved = 1u;
    }
    if (ck_stuck_step(adc_defl, &s->last_defl, &s->stuck_defl) && s->defl_moved) {
        fault |= (uint8_t)CK_FAULT_STUCK_DEFL;
    }
    return fault;
}

uint16_t ck_tick(ck_state_t *s, uint16_t adc_fluid, uint16_t adc_air, uint16_t adc_defl)
{
    uint16_t flags = 0;
    uint8_t fault;
    uint16_t j;
    uint16_t f;
    int32_t v_set;

    /* 0. curve staging: fill the next entries of a linear curve; a complete (pending)
     *    curve swaps in at this tick boundary and starts from a zero integrator. */
    ck_sp_fill_step(s);
    if (ck_sp_swap_if_pending(s)) {
        s->integ_q12_19 = 0;
        flags |= (uint16_t)CK_FLAG_CURVE_SWAPPED;
    }

    /* A 10-bit ADC cannot exceed CK_ADC_MAX; clamp so a bad caller cannot index past a table. */
    if (adc_fluid > (uint16_t)CK_ADC_MAX) {
        adc_fluid = (uint16_t)CK_ADC_MAX;
    }
    if (adc_air > (uint16_t)CK_ADC_MAX) {
        adc_air = (uint16_t)CK_ADC_MAX;
    }
    if (adc_defl > (uint16_t)CK_ADC_MAX) {
        adc_defl = (uint16_t)CK_ADC_MAX;
    }

    /* 1. ADC codes -> pressures, mmHg Q9.6. */
    s->p_fluid_q9_6 = ck_code_to_p_q9_6(adc_fluid);
    s->p_air_q9_6 = ck_code_to_p_q9_6(adc_air);

    /* 2. deflection -> volume, mL Q9.6, interpolated in the flash table. */
    j = (uint16_t)(adc_defl >> CK_VOL_TABLE_SHIFT);
    f = (uint16_t)(adc_defl & (uint16_t)((1u << CK_VOL_TABLE_SHIFT) - 1u));
    s->v_q9_6 = ck_interp(CK_READ_TABLE(ck_vol_table, j), CK_READ_TABLE(ck_vol_table, j + 1u), f,
                          (uint8_t)CK_VOL_TABLE_SHIFT);

    /* 3. set point from the active curve table, clamped to the operating region. */
    v_set = ck_sp_lookup(s, adc_fluid);
    if (v_set < CK_V_SET_MIN_Q9_6) {
        v_set = CK_V_SET_MIN_Q9_6;
    } else if (v_set > CK_V_SET_MAX_Q9_6) {
        v_set = CK_V_SET_MAX_Q9_6;
    }
    s->v_set_q9_6 = (int16_t)v_set;

    /* 4. error, mL Q9.6: v_set in 50..300 mL and v within the volume table's range,
     *    so the difference fits int16_t (checked by golden/header.py). */
    s->e_q9_6 = (int16_t)(v_set - (int32_t)s->v_q9_6);

    if (s->p_air_q9_6 >= CK_P_AIR_LIMIT_Q9_6) {
        flags |= (uint16_t)CK_FLAG_OVERPRESSURE;
    }
    fault = ck_supervise(s, adc_fluid, adc_air, adc_defl, v_set);
    s->fault = fault;
    if (fault != 0u) {
        flags |= (uint16_t)CK_FLAG_SENSOR_FAULT;
    }

    /* 5. output. */
    if (!s->enabled) {
        s->dac = (uint16_t)CK_CENTRE_CODE; /* closed centre, integrator held */
    } else if (s->p_air_q9_6 >= CK_P_AIR_LIMIT_Q9_6 || (fault & (uint8_t)CK_FAULT_AIR)) {
        /* vent, integrator held: over-pressure, or the over-pressure watch is blind */
        s->dac = (uint16_t)CK_VENT_CODE;
    } else if (fault != 0u) {
        s->dac = (uint16_t)CK_CENTRE_CODE; /* volume or set point unknown: closed centre, integrator held */
    } else {
        /* PI, parallel form, DAC codes. */
        int32_t p_term_q13 = (int32_t)s->e_q9_6 * CK_KP_Q8_7;                       /* Q.13 */
        int32_t inc_q12_19 = ((int32_t)s->e_q9_6 * CK_KI_Q0_15 + CK_HALF(CK_KI_SHIFT)) >> CK_KI_SHIFT;
        int32_t cand_q12_19 = s->integ_q12_19 + inc_q12_19;
        int32_t u_cand_q13 = CK_CENTRE_Q13 + p_term_q13
                             + ((cand_q12_19 + CK_HALF(CK_INTEG_TO_U_SHIFT)) >> CK_INTEG_TO_U_SHIFT);
        int32_t u_q13;
        int32_t code;

        /* Clamping anti-windup: hold the integrator while the output is saturated
         * and the increment would drive it further into saturation. */
        if ((u_cand_q13 > CK_U_MAX_Q13 && inc_q12_19 > 0) || (u_cand_q13 < 0 && inc_q12_19 < 0)) {
            flags |= (uint16_t)CK_FLAG_WINDUP_HOLD;
        } else if (cand_q12_19 > CK_INTEG_MAX_Q12_19) {
            s->integ_q12_19 = CK_INTEG_MAX_Q12_19;
            flags |= (uint16_t)CK_FLAG_INTEG_LIMIT;
        } else if (cand_q12_19 < -CK_INTEG_MAX_Q12_19) {
            s->integ_q12_19 = -CK_INTEG_MAX_Q12_19;
            flags |= (uint16_t)CK_FLAG_INTEG_LIMIT;
        } else {
            s->integ_q12_19 = cand_q12_19;
        }

        u_q13 = CK_CENTRE_Q13 + p_term_q13
                + ((s->integ_q12_19 + CK_HALF(CK_INTEG_TO_U_SHIFT)) >> CK_INTEG_TO_U_SHIFT);
        code = (u_q13 + CK_HALF(CK_U_FRAC_BITS)) >> CK_U_FRAC_BITS;
        if (code > CK_DAC_MAX) {
            code = CK_DAC_MAX;
            flags |= (uint16_t)CK_FLAG_SAT_HIGH;
        } else if (code < 0) {
            code = 0;
            flags |= (uint16_t)CK_FLAG_SAT_LOW;
        }
        s->dac = (uint16_t)code;
    }

    if (s->enabled) {
        flags |= (uint16_t)CK_FLAG_ENABLED;
    }
    if (s->load_open) {
        flags |= (uint16_t)CK_FLAG_TABLE_LOADING;
    }
    s->flags = flags;
    s->tick = (uint16_t)(s->tick + 1u); /* wraps modulo 2^16 by the explicit narrowing */

    /* Host link housekeeping: a partial frame older than CK_RX_TIMEOUT_TICKS is dropped. */
    ck_proto_tick(s);
    return s->dac;
}
