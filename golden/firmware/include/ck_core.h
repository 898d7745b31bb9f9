/* ck_core.h: the compliance-chamber controller core: state, init, the 500 Hz tick.
 *
 * No hardware access, no stdio, no malloc, no floating point; written for a
 * 16-bit `int` (every product that can exceed 16 bits is cast to int32_t
 * first). The tick follows docs/datapath.md step by step, with its names.
 * The host link (ck_rx_byte, ck_tx_pop) is in ck_protocol.h; the set-point
 * tables in ck_setpoint.c. All state lives in one statically allocatable
 * struct: a target declares `static ck_state_t ck;` and calls ck_init once.
 *
 * Concurrency contract: ck_tick, ck_rx_byte and ck_tx_pop must not preempt
 * one another (on the PIC18 all three run from the single interrupt vector).
 */
#ifndef CK_CORE_H
#define CK_CORE_H

#include <stdint.h>
#include "ck_params.h"

/* Byte-wise frame parser (ck_protocol.c). */
typedef struct ck_rx {
    uint8_t state;               /* CK_RX_HUNT .. CK_RX_CRC */
    uint8_t len;                 /* payload length of the frame being received */
    uint8_t cmd;                 /* its command byte */
    uint8_t pos;                 /* payload bytes received */
    uint8_t crc;                 /* running CRC-8 over LEN, CMD, payload */
    uint8_t age_ticks;           /* ticks since its start byte */
    uint8_t buf[CK_MAX_PAYLOAD]; /* payload */
} ck_rx_t;

/* Reply queue: ring buffer the TX pump drains (ck_tx_pop). */
typedef struct ck_txq {
    uint8_t buf[CK_TXQ_SIZE];
    uint8_t head;                /* index of the oldest byte */
    uint8_t count;               /* bytes queued */
} ck_txq_t;

typedef struct ck_state {
    /* Outputs of the last tick (docs/datapath.md names). */
    uint16_t dac;                /* DAC code 0..CK_DAC_MAX */
    int32_t integ_q12_19;        /* integrator, DAC codes Q12.19 */
    int16_t p_fluid_q9_6;        /* fluid pressure, mmHg Q9.6 */
    int16_t p_air_q9_6;          /* air pressure, mmHg Q9.6 */
    int16_t v_q9_6;              /* measured volume, mL Q9.6 */
    int16_t v_set_q9_6;          /* volume set point, mL Q9.6 */
    int16_t e_q9_6;              /* error v_set - v, mL Q9.6 */
    uint16_t flags;              /* CK_FLAG_* of the last tick */
    /* Controller configuration. */
    uint8_t enabled;             /* 0: closed centre, integrator held */
    uint16_t tick;               /* ticks run, modulo 2^16 */
    /* Set-point curve: two tables, active and staging (ck_setpoint.c). */
    int16_t sp_table[2][CK_SP_TABLE_LEN];
    uint8_t sp_active;           /* index of the active table */
    uint8_t sp_pending;          /* staging table complete: swap at the next tick start */
    uint8_t sp_pending_kind;     /* CK_CURVE_* of the staged curve */
    uint8_t curve_kind;          /* CK_CURVE_* of the active curve */
    uint16_t slope_q4_12;        /* last linear curve accepted (READ_STATE) */
    int16_t intercept_q9_6;
    uint16_t pending_slope_q4_12;   /* the linear curve being filled / pending */
    int16_t pending_intercept_q9_6;
    uint8_t filling;             /* a linear curve is being filled into staging */
    uint8_t fill_j;              /* next staging entry to fill */
    int32_t fill_acc;            /* (fill_j << S) * CK_P_GAIN + CK_P_OFFSET */
    uint8_t load_open;           /* table load in progress (TABLE_BEGIN seen) */
    uint8_t load_count;          /* entries received in order */
    /* Host link. */
    ck_rx_t rx;
    ck_txq_t tx;
    uint8_t tx_lost;             /* replies dropped for lack of queue room (saturating) */
    /* Sensor supervision (ck_core.c, ck_supervise). */
    uint8_t fault;               /* CK_FAULT_* of the last tick (0: every sensor plausible) */
    uint16_t last_fluid;         /* each channel's code at the last tick ... */
    uint16_t last_air;
    uint16_t last_defl;
    uint8_t stuck_fluid;         /* ... and the ticks it has been unchanged (saturates at CK_STUCK_TICKS) */
    uint8_t stuck_air;
    uint8_t stuck_defl;
    int16_t defl_anchor_q9_6;    /* the set point when the deflection code last changed */
    uint8_t defl_moved;          /* the set point has since moved CK_STUCK_DV_Q9_6 from it */
} ck_state_t;

void ck_init(ck_state_t *s);

/* One 500 Hz tick: the three 10-bit ADC codes in (codes above CK_ADC_MAX are
 * clamped to CK_ADC_MAX), the 12-bit DAC code out. */
uint16_t ck_tick(ck_state_t *s, uint16_t adc_fluid, uint16_t adc_air, uint16_t adc_defl);

/* ADC code -> pressure, mmHg Q9.6 (step 1; also used to fill linear curves). */
int16_t ck_code_to_p_q9_6(uint16_t code);

/* Table interpolation (step 2/3): j = c >> shift, rounded linear between entries. */
int16_t ck_interp(int16_t lo, int16_t hi, uint16_t frac, uint8_t shift);

/* Set-point curve staging (ck_setpoint.c). Each returns 0 or a CK_NAK_* reason
 * and changes nothing when it refuses. */
void ck_sp_init(ck_state_t *s);
uint8_t ck_sp_set_linear(ck_state_t *s, uint16_t slope_q4_12, int16_t intercept_q9_6);
uint8_t ck_sp_begin(ck_state_t *s);
uint8_t ck_sp_entry(ck_state_t *s, uint8_t index, int16_t v_q9_6);
uint8_t ck_sp_commit(ck_state_t *s);
void ck_sp_abort(ck_state_t *s);
/* Tick start: fill the next CK_SP_FILL_PER_TICK entries of a linear curve (marks it
 * pending when complete); then swap in a pending curve (returns 1 when one took effect). */
void ck_sp_fill_step(ck_state_t *s);
uint8_t ck_sp_swap_if_pending(ck_state_t *s);
int16_t ck_sp_lookup(const ck_state_t *s, uint16_t adc_fluid);

#endif /* CK_CORE_H */
