/* ck_protocol.c: host link: frame parser state machine, CRC-8, dispatch, reply queue.
 *
 * PROTOCOL.md is the specification. Order of checks on a complete frame:
 * CRC, command known, length, reply room, then the command's own checks
 * (range, sequence); the first that fails is the NAK's reason, and nothing
 * has been changed. Bytes outside a frame (before a start byte) are dropped.
 * Implementation-defined behaviour used: an explicit narrowing of a uint16_t
 * (uint32_t) above INT16_MAX (INT32_MAX) to int16_t (int32_t) keeps the bits
 * (two's complement) on every target.
 * Never: reads the ADC, writes the DAC, or blocks.
 */
#include "ck_protocol.h"

/* ---- reply queue ---------------------------------------------------------------- */

static uint8_t ck_txq_free(const ck_state_t *s)
{
    return (uint8_t)((uint8_t)CK_TXQ_SIZE - s->tx.count);
}

/* Caller has checked the room. */
static void ck_txq_put(ck_state_t *s, uint8_t byte)
{
    uint8_t tail = (uint8_t)((s->tx.head + s->tx.count) % (uint8_t)CK_TXQ_SIZE);
    s->tx.buf[tail] = byte;
    s->tx.count = (uint8_t)(s->tx.count + 1u);
}

uint8_t ck_tx_pop(ck_state_t *s, uint8_t *byte)
{
    if (s->tx.count == 0u) {
        return 0;
    }
    *byte = s->tx.buf[s->tx.head];
    s->tx.head = (uint8_t)((s->tx.head + 1u) % (uint8_t)CK_TXQ_SIZE);
    s->tx.count = (uint8_t)(s->tx.count - 1u);
    return 1;
}

uint8_t ck_crc8_update(uint8_t crc, uint8_t byte)
{
    /* CRC-8/SMBUS, one table look-up per byte (ck_crc8_table, generated: the bitwise
     * MSB-first division by 0x07 of each byte value). */
    return CK_READ_BYTE(ck_crc8_table, (uint8_t)(crc ^ byte));
}

/* Frame writer: ck_frame_begin, ck_frame_byte..., ck_frame_end; room checked by the caller. */
static uint8_t ck_frame_begin(ck_state_t *s, uint8_t cmd, uint8_t len)
{
    ck_txq_put(s, (uint8_t)CK_SOF);
    ck_txq_put(s, len);
    ck_txq_put(s, cmd);
    return ck_crc8_update(ck_crc8_update(0, len), cmd);
}

static uint8_t ck_frame_byte(ck_state_t *s, uint8_t crc, uint8_t byte)
{
    ck_txq_put(s, byte);
    return ck_crc8_update(crc, byte);
}

static uint8_t ck_frame_u16(ck_state_t *s, uint8_t crc, uint16_t v)
{
    crc = ck_frame_byte(s, crc, (uint8_t)(v & 0xFFu));
    return ck_frame_byte(s, crc, (uint8_t)(v >> 8));
}

static uint8_t ck_frame_i16(ck_state_t *s, uint8_t crc, int16_t v)
{
    return ck_frame_u16(s, crc, (uint16_t)v); /* modulo 2^16: well defined */
}

static uint8_t ck_frame_i32(ck_state_t *s, uint8_t crc, int32_t v)
{
    uint32_t u = (uint32_t)v; /* modulo 2^32: well defined */
    crc = ck_frame_u16(s, crc, (uint16_t)(u & 0xFFFFu));
    return ck_frame_u16(s, crc, (uint16_t)(u >> 16));
}

static void ck_frame_end(ck_state_t *s, uint8_t crc)
{
    ck_txq_put(s, crc);
}

static void ck_lost(ck_state_t *s)
{
    if (s->tx_lost < 255u) {
        s->tx_lost = (uint8_t)(s->tx_lost + 1u);
    }
}

static void ck_send_nak(ck_state_t *s, uint8_t cmd, uint8_t reason)
{
    uint8_t crc;
    if (ck_txq_free(s) < (uint8_t)CK_NAK_FRAME_LEN) {
        ck_lost(s);
        return;
    }
    crc = ck_frame_begin(s, (uint8_t)CK_NAK, 2u);
    crc = ck_frame_byte(s, crc, cmd);
    crc = ck_frame_byte(s, crc, reason);
    ck_frame_end(s, crc);
}

static void ck_send_ack(ck_state_t *s, uint8_t cmd)
{
    ck_frame_end(s, ck_frame_begin(s, (uint8_t)(cmd | (uint8_t)CK_ACK_BIT), 0u));
}

/* ---- request decoding ------------------------------------------------------------ */

static uint16_t ck_rd_u16(const uint8_t *p)
{
    return (uint16_t)((uint16_t)p[0] | (uint16_t)((uint16_t)p[1] << 8));
}

static int16_t ck_rd_i16(const uint8_t *p)
{
    return (int16_t)ck_rd_u16(p); /* two's-complement narrowing (implementation-defined, all targets agree) */
}

static int32_t ck_rd_i32(const uint8_t *p)
{
    uint32_t u = (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
    return (int32_t)u; /* two's-complement narrowing (implementation-defined, all targets agree) */
}

/* Payload length of a request, or 0xFF for an unknown command. */
static uint8_t ck_request_len(uint8_t cmd)
{
    switch (cmd) {
    case CK_CMD_SET_CURVE: return (uint8_t)CK_LEN_SET_CURVE;
    case CK_CMD_SET_ENABLE: return (uint8_t)CK_LEN_SET_ENABLE;
    case CK_CMD_SET_INTEGRATOR: return (uint8_t)CK_LEN_SET_INTEGRATOR;
    case CK_CMD_READ_STATE: return (uint8_t)CK_LEN_READ_STATE;
    case CK_CMD_TABLE_BEGIN: return (uint8_t)CK_LEN_TABLE_BEGIN;
    case CK_CMD_TABLE_ENTRY: return (uint8_t)CK_LEN_TABLE_ENTRY;
    case CK_CMD_TABLE_COMMIT: return (uint8_t)CK_LEN_TABLE_COMMIT;
    case CK_CMD_TABLE_ABORT: return (uint8_t)CK_LEN_TABLE_ABORT;
    case CK_CMD_READ_TABLE_ENTRY: return (uint8_t)CK_LEN_READ_TABLE_ENTRY;
    default: return 0xFFu;
    }
}

/* Whole reply frame length of a successful request (every NAK fits in CK_NAK_FRAME_LEN). */
static uint8_t ck_reply_frame_len(uint8_t cmd)
{
    switch (cmd) {
    case CK_CMD_READ_STATE: return (uint8_t)(4u + (uint8_t)CK_STATE_LEN);
    case CK_CMD_TABLE_ENTRY: return 5u;
    case CK_CMD_READ_TABLE_ENTRY: return 7u;
    default: return 4u;
    }
}

static void ck_reply_state(ck_state_t *s)
{
    uint8_t crc = ck_frame_begin(s, (uint8_t)(CK_CMD_READ_STATE | CK_ACK_BIT), (uint8_t)CK_STATE_LEN);
    crc = ck_frame_u16(s, crc, s->tick);
    crc = ck_frame_u16(s, crc, s->dac);
    crc = ck_frame_i32(s, crc, s->integ_q12_19);
    crc = ck_frame_i16(s, crc, s->v_q9_6);
    crc = ck_frame_i16(s, crc, s->v_set_q9_6);
    crc = ck_frame_i16(s, crc, s->e_q9_6);
    crc = ck_frame_i16(s, crc, s->p_fluid_q9_6);
    crc = ck_frame_i16(s, crc, s->p_air_q9_6);
    crc = ck_frame_u16(s, crc, s->flags);
    crc = ck_frame_byte(s, crc, s->fault);
    crc = ck_frame_byte(s, crc, s->load_count);
    crc = ck_frame_byte(s, crc, s->tx_lost);
    crc = ck_frame_byte(s, crc, s->curve_kind);
    crc = ck_frame_u16(s, crc, s->slope_q4_12);
    crc = ck_frame_i16(s, crc, s->intercept_q9_6);
    crc = ck_frame_byte(s, crc, (uint8_t)CK_PROTOCOL_VERSION);
    ck_frame_end(s, crc);
}

/* A frame with a good CRC: check, execute, reply. */
static void ck_dispatch(ck_state_t *s)
{
    uint8_t cmd = s->rx.cmd;
    const uint8_t *p = s->rx.buf;
    uint8_t want = ck_request_len(cmd);
    uint8_t need = ck_reply_frame_len(cmd);
    uint8_t reason = 0;
    uint8_t crc;

    if (want == 0xFFu) {
        ck_send_nak(s, cmd, (uint8_t)CK_NAK_UNKNOWN_COMMAND);
        return;
    }
    if (s->rx.len != want) {
        ck_send_nak(s, cmd, (uint8_t)CK_NAK_BAD_LENGTH);
        return;
    }
    if (need < (uint8_t)CK_NAK_FRAME_LEN) {
        need = (uint8_t)CK_NAK_FRAME_LEN; /* room for whichever reply the command ends in */
    }
    if (ck_txq_free(s) < need) {
        ck_send_nak(s, cmd, (uint8_t)CK_NAK_OVERFLOW); /* not executed */
        return;
    }

    switch (cmd) {
    case CK_CMD_SET_CURVE:
        reason = ck_sp_set_linear(s, ck_rd_u16(p), ck_rd_i16(p + 2));
        break;
    case CK_CMD_SET_ENABLE:
        if (p[0] > 1u) {
            reason = (uint8_t)CK_NAK_OUT_OF_RANGE;
        } else {
            s->enabled = p[0];
        }
        break;
    case CK_CMD_SET_INTEGRATOR: {
        int32_t x = ck_rd_i32(p);
        if (x > CK_INTEG_MAX_Q12_19 || x < -CK_INTEG_MAX_Q12_19) {
            reason = (uint8_t)CK_NAK_OUT_OF_RANGE;
        } else {
            s->integ_q12_19 = x; /* takes effect in the next tick (zeroed there if a curve swaps in) */
        }
        break;
    }
    case CK_CMD_READ_STATE:
        ck_reply_state(s);
        return;
    case CK_CMD_TABLE_BEGIN:
        reason = ck_sp_begin(s);
        break;
    case CK_CMD_TABLE_ENTRY:
        reason = ck_sp_entry(s, p[0], ck_rd_i16(p + 1));
        if (!reason) {
            crc = ck_frame_begin(s, (uint8_t)(cmd | (uint8_t)CK_ACK_BIT), 1u);
            ck_frame_end(s, ck_frame_byte(s, crc, p[0]));
            return;
        }
        break;
    case CK_CMD_TABLE_COMMIT:
        reason = ck_sp_commit(s);
        break;
    case CK_CMD_TABLE_ABORT:
        ck_sp_abort(s);
        break;
    case CK_CMD_READ_TABLE_ENTRY:
        if (p[0] >= (uint8_t)CK_SP_TABLE_LEN) {
            reason = (uint8_t)CK_NAK_OUT_OF_RANGE;
        } else {
            crc = ck_frame_begin(s, (uint8_t)(cmd | (uint8_t)CK_ACK_BIT), 3u);
            crc = ck_frame_byte(s, crc, p[0]);
            crc = ck_frame_i16(s, crc, s->sp_table[s->sp_active][p[0]]);
            ck_frame_end(s, crc);
            return;
        }
        break;
    default:
        break; /* unreachable: ck_request_len knows every command handled above */
    }
    if (reason) {
        ck_send_nak(s, cmd, reason);
    } else {
        ck_send_ack(s, cmd);
    }
}

/* ---- parser ---------------------------------------------------------------------- */

void ck_proto_init(ck_state_t *s)
{
    s->rx.state = (uint8_t)CK_RX_HUNT;
    s->rx.len = 0;
    s->rx.cmd = 0;
    s->rx.pos = 0;
    s->rx.crc = 0;
    s->rx.age_ticks = 0;
    s->tx.head = 0;
    s->tx.count = 0;
}

void ck_rx_byte(ck_state_t *s, uint8_t byte)
{
    ck_rx_t *rx = &s->rx;
    switch (rx->state) {
    case CK_RX_HUNT:
        if (byte == (uint8_t)CK_SOF) {
            rx->state = (uint8_t)CK_RX_LEN;
            rx->age_ticks = 0;
        }
        break; /* anything else between frames is dropped silently */
    case CK_RX_LEN:
        if (byte > (uint8_t)CK_MAX_PAYLOAD) {
            rx->state = (uint8_t)CK_RX_HUNT;
            ck_send_nak(s, 0u, (uint8_t)CK_NAK_BAD_LENGTH); /* command not yet known */
        } else {
            rx->len = byte;
            rx->crc = ck_crc8_update(0, byte);
            rx->state = (uint8_t)CK_RX_CMD;
        }
        break;
    case CK_RX_CMD:
        rx->cmd = byte;
        rx->crc = ck_crc8_update(rx->crc, byte);
        rx->pos = 0;
        rx->state = (uint8_t)(rx->len ? CK_RX_PAYLOAD : CK_RX_CRC);
        break;
    case CK_RX_PAYLOAD:
        rx->buf[rx->pos] = byte;
        rx->pos = (uint8_t)(rx->pos + 1u);
        rx->crc = ck_crc8_update(rx->crc, byte);
        if (rx->pos == rx->len) {
            rx->state = (uint8_t)CK_RX_CRC;
        }
        break;
    default: /* CK_RX_CRC */
        rx->state = (uint8_t)CK_RX_HUNT;
        if (byte != rx->crc) {
            ck_send_nak(s, rx->cmd, (uint8_t)CK_NAK_BAD_CRC);
        } else {
            ck_dispatch(s);
        }
        break;
    }
}

void ck_proto_tick(ck_state_t *s)
{
    ck_rx_t *rx = &s->rx;
    if (rx->state == (uint8_t)CK_RX_HUNT) {
        return;
    }
    rx->age_ticks = (uint8_t)(rx->age_ticks + 1u);
    if (rx->age_ticks >= (uint8_t)CK_RX_TIMEOUT_TICKS) {
        /* The command byte is known once the parser is past CK_RX_CMD. */
        uint8_t cmd = (rx->state > (uint8_t)CK_RX_CMD) ? rx->cmd : 0u;
        rx->state = (uint8_t)CK_RX_HUNT;
        ck_send_nak(s, cmd, (uint8_t)CK_NAK_TIMEOUT);
    }
}
