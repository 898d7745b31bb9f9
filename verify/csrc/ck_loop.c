/* ck_loop.c: host-only helpers linked with the firmware for the model's checks (verify/c_ffi.py).
 *
 * ckl_run_stream: the target main's loop (feed host bytes, ck_tick, ck_record_encode)
 * over a whole raw tick stream in one call, so timing and differential tests are not
 * dominated by per-tick ctypes calls. ckl_state_fields: every field of ck_state_t in
 * the order of ref.int_model.STATE_FIELDS (the model's state layout). ckl_sweep: one
 * tick from a copy of a template state per input row (stateless checks).
 * Never: linked into a target, or computes a datapath value itself.
 */
#include <string.h>
#include "ck_core.h"
#include "ck_protocol.h"
#include "ck_record.h"

uint32_t ckl_state_size(void);
uint32_t ckl_n_fields(void);
void ckl_state_fields(const ck_state_t *s, int32_t *out);
int32_t ckl_run_stream(ck_state_t *s, const uint8_t *stream, uint32_t len, uint32_t n_ticks, uint8_t *out,
                       uint32_t cap, uint32_t *out_len);
void ckl_sweep(const ck_state_t *tmpl, const uint16_t *adc, const int32_t *integ, uint32_t n, int32_t *out);

#define CKL_N_SCALARS 41u

uint32_t ckl_state_size(void)
{
    return (uint32_t)sizeof(ck_state_t);
}

uint32_t ckl_n_fields(void)
{
    return CKL_N_SCALARS + 2u * (uint32_t)CK_SP_TABLE_LEN;
}

void ckl_state_fields(const ck_state_t *s, int32_t *out)
{
    uint32_t i = 0;
    uint32_t j;
    out[i++] = s->dac;
    out[i++] = s->integ_q12_19;
    out[i++] = s->p_fluid_q9_6;
    out[i++] = s->p_air_q9_6;
    out[i++] = s->v_q9_6;
    out[i++] = s->v_set_q9_6;
    out[i++] = s->e_q9_6;
    out[i++] = s->flags;
    out[i++] = s->enabled;
    out[i++] = s->tick;
    out[i++] = s->sp_active;
    out[i++] = s->sp_pending;
    out[i++] = s->sp_pending_kind;
    out[i++] = s->curve_kind;
    out[i++] = s->slope_q4_12;
    out[i++] = s->intercept_q9_6;
    out[i++] = s->pending_slope_q4_12;
    out[i++] = s->pending_intercept_q9_6;
    out[i++] = s->filling;
    out[i++] = s->fill_j;
    out[i++] = s->fill_acc;
    out[i++] = s->load_open;
    out[i++] = s->load_count;
    out[i++] = s->rx.state;
    out[i++] = s->rx.len;
    out[i++] = s->rx.cmd;
    out[i++] = s->rx.pos;
    out[i++] = s->rx.crc;
    out[i++] = s->rx.age_ticks;
    out[i++] = s->tx.head;
    out[i++] = s->tx.count;
    out[i++] = s->tx_lost;
    out[i++] = s->fault;
    out[i++] = s->last_fluid;
    out[i++] = s->last_air;
    out[i++] = s->last_defl;
    out[i++] = s->stuck_fluid;
    out[i++] = s->stuck_air;
    out[i++] = s->stuck_defl;
    out[i++] = s->defl_anchor_q9_6;
    out[i++] = s->defl_moved;
    for (j = 0; j < (uint32_t)CK_SP_TABLE_LEN; j++) {
        out[i++] = s->sp_table[0][j];
    }
    for (j = 0; j < (uint32_t)CK_SP_TABLE_LEN; j++) {
        out[i++] = s->sp_table[1][j];
    }
}

/* Returns the number of ticks run (== n_ticks), or -(tick + 1) when the stream is
 * truncated at that tick or out has no room for its record. */
int32_t ckl_run_stream(ck_state_t *s, const uint8_t *stream, uint32_t len, uint32_t n_ticks, uint8_t *out,
                       uint32_t cap, uint32_t *out_len)
{
    uint32_t pos = 0;
    uint32_t at = 0;
    uint32_t t;
    for (t = 0; t < n_ticks; t++) {
        uint16_t a0;
        uint16_t a1;
        uint16_t a2;
        uint8_t n;
        uint8_t b;
        if (len - pos < 7u || cap - at < (uint32_t)CK_RECORD_MAX) {
            *out_len = at;
            return -(int32_t)t - 1;
        }
        a0 = (uint16_t)(stream[pos] | (uint16_t)(stream[pos + 1u] << 8));
        a1 = (uint16_t)(stream[pos + 2u] | (uint16_t)(stream[pos + 3u] << 8));
        a2 = (uint16_t)(stream[pos + 4u] | (uint16_t)(stream[pos + 5u] << 8));
        n = stream[pos + 6u];
        pos += 7u;
        if (len - pos < n) {
            *out_len = at;
            return -(int32_t)t - 1;
        }
        for (b = 0; b < n; b++) {
            ck_rx_byte(s, stream[pos + b]);
        }
        pos += n;
        (void)ck_tick(s, a0, a1, a2);
        at += ck_record_encode(s, out + at);
    }
    *out_len = at;
    return (int32_t)n_ticks;
}

/* Per row i: copy tmpl, set the integrator to integ[i], one tick on adc[3i..3i+2];
 * out[8i..8i+7] = dac, integ, v, v_set, e, flags, p_fluid, p_air (record order). */
void ckl_sweep(const ck_state_t *tmpl, const uint16_t *adc, const int32_t *integ, uint32_t n, int32_t *out)
{
    ck_state_t s;
    uint32_t i;
    for (i = 0; i < n; i++) {
        memcpy(&s, tmpl, sizeof s);
        s.integ_q12_19 = integ[i];
        (void)ck_tick(&s, adc[3u * i], adc[3u * i + 1u], adc[3u * i + 2u]);
        out[8u * i] = s.dac;
        out[8u * i + 1u] = s.integ_q12_19;
        out[8u * i + 2u] = s.v_q9_6;
        out[8u * i + 3u] = s.v_set_q9_6;
        out[8u * i + 4u] = s.e_q9_6;
        out[8u * i + 5u] = s.flags;
        out[8u * i + 6u] = s.p_fluid_q9_6;
        out[8u * i + 7u] = s.p_air_q9_6;
    }
}
