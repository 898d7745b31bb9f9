/* fuzz_common.h: the invariants both libFuzzer harnesses check, and the reply-stream checker.
 *
 * Host-only test code (libFuzzer, ASan, UBSan); never linked into a target.
 * Every violated invariant calls __builtin_trap(), which libFuzzer reports as a
 * crash and saves the input. The invariants (golden/fuzz/README.md):
 *   I1 DAC code in 0..CK_DAC_MAX
 *   I2 |integ_q12_19| <= CK_INTEG_MAX_Q12_19
 *   I3 disabled -> DAC == CK_CENTRE_CODE
 *   I4 enabled and p_air >= CK_P_AIR_LIMIT_Q9_6 -> DAC == CK_VENT_CODE; OVERPRESSURE flag iff p_air >= limit
 *   I5 v_set in the operating region CK_V_SET_MIN..MAX
 *   I6 reply queue bounded (count <= CK_TXQ_SIZE, head < CK_TXQ_SIZE), parser indices in range
 *   I7 the active set-point table is non-decreasing (linear curves have slope >= 0,
 *      loaded tables are checked monotone at commit)
 *   I8 a frame with a bad CRC changes nothing but the parser and the reply queue
 *      (which receives exactly one NAK BAD_CRC, or tx_lost counts it)
 *   I9 the reply bytes are a sequence of whole frames with correct CRCs
 *   I10 SENSOR_FAULT flag iff a fault bit is set; enabled with an air-channel fault -> vent;
 *       enabled with any other fault (and no over-pressure) -> closed centre; a fault bit
 *       only for a check that fails on this tick's codes (range) or counters (frozen)
 */
#ifndef FUZZ_COMMON_H
#define FUZZ_COMMON_H

#include <stdint.h>
#include <string.h>

#include "ck_core.h"
#include "ck_protocol.h"
#include "ck_record.h"

#define FUZZ_CHECK(cond) \
    do { \
        if (!(cond)) { \
            __builtin_trap(); \
        } \
    } while (0)

static inline void fuzz_check_tick(const ck_state_t *s)
{
    const int16_t *t = s->sp_table[s->sp_active & 1u];
    uint8_t j;
    FUZZ_CHECK(s->dac <= (uint16_t)CK_DAC_MAX);                                           /* I1 */
    FUZZ_CHECK(s->integ_q12_19 <= CK_INTEG_MAX_Q12_19 && s->integ_q12_19 >= -CK_INTEG_MAX_Q12_19); /* I2 */
    if (!s->enabled) {
        FUZZ_CHECK(s->dac == (uint16_t)CK_CENTRE_CODE);                                   /* I3 */
        FUZZ_CHECK(!(s->flags & CK_FLAG_ENABLED));
    } else {
        FUZZ_CHECK(s->flags & CK_FLAG_ENABLED);
        if (s->p_air_q9_6 >= CK_P_AIR_LIMIT_Q9_6) {
            FUZZ_CHECK(s->dac == (uint16_t)CK_VENT_CODE);                                 /* I4 */
        }
    }
    FUZZ_CHECK(((s->flags & CK_FLAG_OVERPRESSURE) != 0) == (s->p_air_q9_6 >= CK_P_AIR_LIMIT_Q9_6));
    FUZZ_CHECK(((s->flags & CK_FLAG_SENSOR_FAULT) != 0) == (s->fault != 0u));                      /* I10 */
    FUZZ_CHECK((s->fault & ~(uint8_t)0x3Fu) == 0u);
    if (s->enabled && (s->fault & (uint8_t)CK_FAULT_AIR)) {
        FUZZ_CHECK(s->dac == (uint16_t)CK_VENT_CODE);
    } else if (s->enabled && s->fault != 0u && s->p_air_q9_6 < CK_P_AIR_LIMIT_Q9_6) {
        FUZZ_CHECK(s->dac == (uint16_t)CK_CENTRE_CODE);
    }
    if (s->fault & (uint8_t)CK_FAULT_RANGE_FLUID) {
        FUZZ_CHECK(s->last_fluid < (uint16_t)CK_P_CODE_MIN || s->last_fluid > (uint16_t)CK_P_CODE_MAX);
    }
    if (s->fault & (uint8_t)CK_FAULT_RANGE_DEFL) {
        FUZZ_CHECK(s->last_defl < (uint16_t)CK_DEFL_CODE_MIN || s->last_defl > (uint16_t)CK_DEFL_CODE_MAX);
    }
    if (s->fault & (uint8_t)(CK_FAULT_STUCK_FLUID | CK_FAULT_STUCK_AIR | CK_FAULT_STUCK_DEFL)) {
        FUZZ_CHECK(s->stuck_fluid >= (uint8_t)CK_STUCK_TICKS || s->stuck_air >= (uint8_t)CK_STUCK_TICKS
                   || s->stuck_defl >= (uint8_t)CK_STUCK_TICKS);
    }
    FUZZ_CHECK(s->v_set_q9_6 >= CK_V_SET_MIN_Q9_6 && s->v_set_q9_6 <= CK_V_SET_MAX_Q9_6); /* I5 */
    FUZZ_CHECK(s->e_q9_6 == (int16_t)(s->v_set_q9_6 - s->v_q9_6));
    FUZZ_CHECK(s->v_q9_6 >= CK_VOL_TABLE_MIN_Q9_6 && s->v_q9_6 <= CK_VOL_TABLE_MAX_Q9_6);
    FUZZ_CHECK(s->sp_active <= 1u);
    /* I7 on every swap and every 8th tick (the active table changes only at a swap; the full
     * scan each tick would cost a third of the harness's time) */
    if ((s->flags & CK_FLAG_CURVE_SWAPPED) || (s->tick & 7u) == 0u) {
        for (j = 1; j < (uint8_t)CK_SP_TABLE_LEN; j++) {
            FUZZ_CHECK(t[j] >= t[j - 1u]);                                                /* I7 */
        }
    }
    FUZZ_CHECK(s->load_count <= (uint8_t)CK_SP_TABLE_LEN && s->fill_j <= (uint8_t)CK_SP_TABLE_LEN);
}

static inline void fuzz_check_link(const ck_state_t *s)
{
    FUZZ_CHECK(s->tx.count <= (uint8_t)CK_TXQ_SIZE && s->tx.head < (uint8_t)CK_TXQ_SIZE); /* I6 */
    FUZZ_CHECK(s->rx.state <= (uint8_t)CK_RX_CRC);
    FUZZ_CHECK(s->rx.len <= (uint8_t)CK_MAX_PAYLOAD);
    /* pos is meaningful only once the command byte is in (the parser resets it there) */
    if (s->rx.state == (uint8_t)CK_RX_PAYLOAD) {
        FUZZ_CHECK(s->rx.pos < s->rx.len);
    } else if (s->rx.state == (uint8_t)CK_RX_CRC) {
        FUZZ_CHECK(s->rx.pos == s->rx.len);
    }
    FUZZ_CHECK(s->rx.state == (uint8_t)CK_RX_HUNT || s->rx.age_ticks < (uint8_t)CK_RX_TIMEOUT_TICKS);
}

/* I9: a streaming checker of the reply bytes (the host's view). */
typedef struct fuzz_replies {
    uint8_t buf[3u + 255u + 1u];
    uint16_t n;       /* bytes of the current frame so far */
    uint32_t frames;  /* whole frames seen */
} fuzz_replies_t;

static inline void fuzz_reply_byte(fuzz_replies_t *r, uint8_t b)
{
    uint16_t want;
    if (r->n == 0u) {
        FUZZ_CHECK(b == (uint8_t)CK_SOF);
    }
    r->buf[r->n] = b;
    r->n = (uint16_t)(r->n + 1u);
    if (r->n < 3u) {
        return;
    }
    want = (uint16_t)(4u + r->buf[1]);
    FUZZ_CHECK(r->buf[1] <= (uint8_t)CK_STATE_LEN);
    if (r->n == want) {
        uint8_t crc = 0;
        uint16_t i;
        for (i = 1; i + 1u < want; i++) {
            crc = ck_crc8_update(crc, r->buf[i]);
        }
        FUZZ_CHECK(crc == r->buf[want - 1u]);
        r->n = 0;
        r->frames++;
    }
}

/* Pop every pending reply byte into the checker. */
static inline void fuzz_drain(ck_state_t *s, fuzz_replies_t *r)
{
    uint8_t b;
    while (ck_tx_pop(s, &b)) {
        fuzz_reply_byte(r, b);
    }
    FUZZ_CHECK(s->tx.count == 0u);
}

/* Everything a bad-CRC frame must leave alone: all but the parser, the reply queue, tx_lost. */
static inline int fuzz_same_control_state(const ck_state_t *a, const ck_state_t *b)
{
    return a->dac == b->dac && a->integ_q12_19 == b->integ_q12_19 && a->p_fluid_q9_6 == b->p_fluid_q9_6
           && a->p_air_q9_6 == b->p_air_q9_6 && a->v_q9_6 == b->v_q9_6 && a->v_set_q9_6 == b->v_set_q9_6
           && a->e_q9_6 == b->e_q9_6 && a->flags == b->flags && a->enabled == b->enabled && a->tick == b->tick
           && a->fault == b->fault && a->stuck_fluid == b->stuck_fluid && a->stuck_air == b->stuck_air
           && a->stuck_defl == b->stuck_defl
           && memcmp(a->sp_table, b->sp_table, sizeof a->sp_table) == 0 && a->sp_active == b->sp_active
           && a->sp_pending == b->sp_pending && a->sp_pending_kind == b->sp_pending_kind
           && a->curve_kind == b->curve_kind && a->slope_q4_12 == b->slope_q4_12
           && a->intercept_q9_6 == b->intercept_q9_6 && a->pending_slope_q4_12 == b->pending_slope_q4_12
           && a->pending_intercept_q9_6 == b->pending_intercept_q9_6 && a->filling == b->filling
           && a->fill_j == b->fill_j && a->fill_acc == b->fill_acc && a->load_open == b->load_open
           && a->load_count == b->load_count;
}

/* I8: deliver a well-formed frame (cmd, payload from the fuzz data) with its CRC corrupted
 * by `flip` (nonzero) while the parser hunts; nothing but the link may change. */
static inline void fuzz_bad_crc_frame(ck_state_t *s, uint8_t cmd, const uint8_t *payload, uint8_t len, uint8_t flip)
{
    static ck_state_t before;
    uint8_t crc, i, q0, lost0;
    if (s->rx.state != (uint8_t)CK_RX_HUNT) {
        return;
    }
    if (len > (uint8_t)CK_MAX_PAYLOAD) {
        len = (uint8_t)CK_MAX_PAYLOAD;
    }
    if (flip == 0u) {
        flip = 1u;
    }
    memcpy(&before, s, sizeof before);
    q0 = s->tx.count;
    lost0 = s->tx_lost;
    crc = ck_crc8_update(ck_crc8_update(0, len), cmd);
    ck_rx_byte(s, (uint8_t)CK_SOF);
    ck_rx_byte(s, len);
    ck_rx_byte(s, cmd);
    for (i = 0; i < len; i++) {
        crc = ck_crc8_update(crc, payload[i]);
        ck_rx_byte(s, payload[i]);
    }
    ck_rx_byte(s, (uint8_t)(crc ^ flip));
    FUZZ_CHECK(fuzz_same_control_state(&before, s));
    FUZZ_CHECK(s->rx.state == (uint8_t)CK_RX_HUNT);
    if (q0 + (uint8_t)CK_NAK_FRAME_LEN <= (uint8_t)CK_TXQ_SIZE) {
        /* Exactly one NAK(cmd, BAD_CRC) appended. */
        uint8_t k = (uint8_t)((s->tx.head + q0) % (uint8_t)CK_TXQ_SIZE);
        FUZZ_CHECK(s->tx.count == (uint8_t)(q0 + CK_NAK_FRAME_LEN) && s->tx_lost == lost0);
        FUZZ_CHECK(s->tx.buf[(k + 2u) % CK_TXQ_SIZE] == (uint8_t)CK_NAK);
        FUZZ_CHECK(s->tx.buf[(k + 3u) % CK_TXQ_SIZE] == cmd);
        FUZZ_CHECK(s->tx.buf[(k + 4u) % CK_TXQ_SIZE] == (uint8_t)CK_NAK_BAD_CRC);
    } else {
        FUZZ_CHECK(s->tx.count == q0 && s->tx_lost == (uint8_t)(lost0 < 255u ? lost0 + 1u : 255u));
    }
}

#endif /* FUZZ_COMMON_H */
