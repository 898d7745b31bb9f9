/* ck_access.c: read-outs for the host shared library (ctypes); never linked into a target.
 *
 * ck_state_t's layout is the compiler's; Python reads the state through these
 * functions (and ck_record_encode), never by offsets.
 */
#include "ck_core.h"
#include "ck_protocol.h"

uint16_t ck_state_size(void);
int16_t ck_sp_table_entry(const ck_state_t *s, uint8_t which, uint8_t j);
uint8_t ck_state_byte(const ck_state_t *s, uint8_t field);
uint16_t ck_vol_table_entry(uint8_t j);
uint8_t ck_tx_count(const ck_state_t *s);

uint16_t ck_state_size(void)
{
    return (uint16_t)sizeof(ck_state_t);
}

/* which = 0: active table, 1: staging table. */
int16_t ck_sp_table_entry(const ck_state_t *s, uint8_t which, uint8_t j)
{
    uint8_t t = which ? (uint8_t)(s->sp_active ^ 1u) : s->sp_active;
    return s->sp_table[t][j % (uint8_t)CK_SP_TABLE_LEN];
}

/* Small configuration fields: 0 enabled, 1 sp_pending, 2 load_open, 3 load_count,
 * 4 curve_kind, 5 rx.state, 6 tx_lost, 7 rx.age_ticks, 8 fault. */
uint8_t ck_state_byte(const ck_state_t *s, uint8_t field)
{
    switch (field) {
    case 0: return s->enabled;
    case 1: return s->sp_pending;
    case 2: return s->load_open;
    case 3: return s->load_count;
    case 4: return s->curve_kind;
    case 5: return s->rx.state;
    case 6: return s->tx_lost;
    case 7: return s->rx.age_ticks;
    case 8: return s->fault;
    default: return 0xFFu;
    }
}

uint16_t ck_vol_table_entry(uint8_t j)
{
    return (uint16_t)CK_READ_TABLE(ck_vol_table, j % (uint8_t)CK_VOL_TABLE_LEN);
}

uint8_t ck_tx_count(const ck_state_t *s)
{
    return s->tx.count;
}
