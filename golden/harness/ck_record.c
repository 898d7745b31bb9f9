/* ck_record.c: encoder of the per-tick vector record (layout in ck_record.h). */
#include "ck_record.h"
#include "ck_protocol.h"

static uint16_t ck_put_u16(uint8_t *buf, uint16_t at, uint16_t v)
{
    buf[at] = (uint8_t)(v & 0xFFu);
    buf[at + 1u] = (uint8_t)(v >> 8);
    return (uint16_t)(at + 2u);
}

static uint16_t ck_put_i16(uint8_t *buf, uint16_t at, int16_t v)
{
    return ck_put_u16(buf, at, (uint16_t)v); /* modulo 2^16: well defined */
}

uint16_t ck_record_encode(ck_state_t *s, uint8_t *buf)
{
    uint16_t at = 0;
    uint16_t n_at;
    uint8_t n = 0;
    uint8_t b;
    uint32_t integ = (uint32_t)s->integ_q12_19; /* modulo 2^32: well defined */

    at = ck_put_u16(buf, at, s->dac);
    at = ck_put_u16(buf, at, (uint16_t)(integ & 0xFFFFu));
    at = ck_put_u16(buf, at, (uint16_t)(integ >> 16));
    at = ck_put_i16(buf, at, s->v_q9_6);
    at = ck_put_i16(buf, at, s->v_set_q9_6);
    at = ck_put_i16(buf, at, s->e_q9_6);
    at = ck_put_u16(buf, at, s->flags);
    at = ck_put_i16(buf, at, s->p_fluid_q9_6);
    at = ck_put_i16(buf, at, s->p_air_q9_6);
    n_at = at;
    at = (uint16_t)(at + 1u);
    while (ck_tx_pop(s, &b)) {
        buf[at] = b;
        at = (uint16_t)(at + 1u);
        n = (uint8_t)(n + 1u);
    }
    buf[n_at] = n;
    return at;
}
