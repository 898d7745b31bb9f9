/* fuzz_tick.c: libFuzzer harness of the 500 Hz tick fed arbitrary ADC streams with interleaved frames.
 *
 * The input is read as the stimulus tick stream (C_API.md), one record per tick:
 *   u16 adc_fluid, u16 adc_air, u16 adc_defl (little-endian), u8 n, n host bytes
 * CHOICE: each ADC code is MASKED to its low 10 bits (code & 0x3FF), so every input is a
 * stream a real 10-bit converter could deliver and a valid stimulus file could carry
 * (golden/harness/harness.c rejects codes above 1023); the core's clamp of larger codes
 * is exercised by fuzz_protocol.c instead. A record whose n runs past the end of the
 * input keeps the bytes that are there; fewer than 7 bytes left end the stream.
 * golden/fuzz/differential.py decodes inputs exactly this way (decode_tick_input).
 * Per tick, as a target main: feed the n bytes to ck_rx_byte, ck_tick, ck_record_encode
 * (which pops the replies); the record's reply bytes go through the frame checker.
 * After the stream: CK_RX_TIMEOUT_TICKS + 1 idle ticks and one bad-CRC probe.
 * Invariants: fuzz_common.h. Host-only test code; never linked into a target.
 */
#include <stddef.h>
#include <stdint.h>

#include "fuzz_common.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static ck_state_t g_st;
static fuzz_replies_t g_rep;
static uint8_t g_rec[CK_RECORD_MAX];

static void fuzz_tick_record(uint16_t a0, uint16_t a1, uint16_t a2)
{
    uint16_t len, k;
    (void)ck_tick(&g_st, a0, a1, a2);
    fuzz_check_tick(&g_st);
    fuzz_check_link(&g_st);
    len = ck_record_encode(&g_st, g_rec);
    FUZZ_CHECK(len >= CK_RECORD_FIXED && len <= CK_RECORD_MAX);
    FUZZ_CHECK((uint16_t)(CK_RECORD_FIXED + g_rec[CK_RECORD_FIXED - 1u]) == len);
    FUZZ_CHECK(g_st.tx.count == 0u);
    /* The record's fixed part is the state just checked (u16 dac at 0, u16 flags at 12). */
    FUZZ_CHECK((uint16_t)(g_rec[0] | (g_rec[1] << 8)) == g_st.dac);
    FUZZ_CHECK((uint16_t)(g_rec[12] | (g_rec[13] << 8)) == g_st.flags);
    for (k = CK_RECORD_FIXED; k < len; k++) {
        fuzz_reply_byte(&g_rep, g_rec[k]);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    size_t at = 0, i;

    ck_init(&g_st);
    memset(&g_rep, 0, sizeof g_rep);
    while (size - at >= 7u) {
        uint16_t a0 = (uint16_t)((data[at] | (data[at + 1u] << 8)) & 0x3FF);
        uint16_t a1 = (uint16_t)((data[at + 2u] | (data[at + 3u] << 8)) & 0x3FF);
        uint16_t a2 = (uint16_t)((data[at + 4u] | (data[at + 5u] << 8)) & 0x3FF);
        size_t n = data[at + 6u];
        at += 7u;
        if (n > size - at) {
            n = size - at;
        }
        for (i = 0; i < n; i++) {
            ck_rx_byte(&g_st, data[at + i]);
            fuzz_check_link(&g_st);
        }
        at += n;
        fuzz_tick_record(a0, a1, a2);
    }
    for (i = 0; i <= (size_t)CK_RX_TIMEOUT_TICKS; i++) {
        fuzz_tick_record(512u, 0u, 512u);
    }
    FUZZ_CHECK(g_st.rx.state == (uint8_t)CK_RX_HUNT);
    if (size >= 8u) {
        fuzz_bad_crc_frame(&g_st, data[size - 1u], data + size - 8u, 7u, data[size - 2u]);
    }
    fuzz_tick_record(512u, 0u, 512u);
    FUZZ_CHECK(g_rep.n == 0u);
    return 0;
}
