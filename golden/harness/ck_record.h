/* ck_record.h: the per-tick vector record, shared by every harness (host, AVR, SDCC).
 *
 * Layout (little-endian, golden/vectors/FORMAT.md):
 *   u16 dac, i32 integ_q12_19, i16 v_q9_6, i16 v_set_q9_6, i16 e_q9_6, u16 flags,
 *   i16 p_fluid_q9_6, i16 p_air_q9_6, u8 n, n reply bytes.
 * Portable C99: no stdio, no malloc. Never: changes the controller state other
 * than popping the reply queue.
 */
#ifndef CK_RECORD_H
#define CK_RECORD_H

#include <stdint.h>
#include "ck_core.h"

#define CK_RECORD_FIXED 19u
#define CK_RECORD_MAX (CK_RECORD_FIXED + CK_TXQ_SIZE)

/* Encode the record of the tick just run (outputs + all pending reply bytes,
 * popped) into buf; returns its length (<= CK_RECORD_MAX). */
uint16_t ck_record_encode(ck_state_t *s, uint8_t *buf);

#endif /* CK_RECORD_H */
