/* ck_params.h: every datapath constant and protocol identifier of the firmware.
 * GENERATED — do not edit. Source: ref/datapath_constants.py and golden/protocol.py,
 * rendered by golden/header.py (python -m golden.header).
 * generator sha256: 0fe92c4347a6702b4f70b7839314a585cedebf5780773c3818f836681998c833
 */

#ifndef CK_PARAMS_H
#define CK_PARAMS_H

#include <stdint.h>
#include "ck_port.h"

/* Datapath constants. Beside each: the real value it stands for, the value the
 * integer represents (value / 2^frac_bits), and the rounding error (abs, rel). */

/* ADC resolution. int16_t, bit, exact integer:
 *   real 10.0, represented 10.0, error 0 */
#define CK_ADC_BITS (10)
/* largest ADC code. int16_t, code, exact integer:
 *   real 1023.0, represented 1023.0, error 0 */
#define CK_ADC_MAX (1023)
/* largest DAC code. int16_t, code, exact integer:
 *   real 4095.0, represented 4095.0, error 0 */
#define CK_DAC_MAX (4095)
/* fraction bits of volume/pressure/error. int16_t, bit, exact integer:
 *   real 6.0, represented 6.0, error 0 */
#define CK_V_FRAC_BITS (6)
/* shift after the pressure multiply. int16_t, bit, exact integer:
 *   real 16.0, represented 16.0, error 0 */
#define CK_P_CONV_SHIFT (16)
/* pressure per code, scaled by 2^16 before the shift. int32_t, Q9.6 mmHg per ADC code, 2^-16 scale:
 *   real 20.201142657761412, represented 20.201141357421875, error -1.300e-06 abs, -6.437e-08 rel */
#define CK_P_GAIN (INT32_C(1323902))
/* pressure of code 0 (bin middle) plus the rounding half-LSB, scaled by 2^16. int32_t, Q9.6 mmHg, 2^-16 scale:
 *   real -2057.996436825888, represented -2057.9964294433594, error +7.383e-06 abs, -3.587e-09 rel */
#define CK_P_OFFSET (INT32_C(-134872854))
/* deflection codes per volume entry = 2^shift. int16_t, bit, exact integer:
 *   real 4.0, represented 4.0, error 0 */
#define CK_VOL_TABLE_SHIFT (4)
/* volume table entries. int16_t, entry, exact integer:
 *   real 65.0, represented 65.0, error 0 */
#define CK_VOL_TABLE_LEN (65)
/* pressure codes per set-point entry = 2^shift. int16_t, bit, exact integer:
 *   real 4.0, represented 4.0, error 0 */
#define CK_SP_TABLE_SHIFT (4)
/* set-point table entries. int16_t, entry, exact integer:
 *   real 65.0, represented 65.0, error 0 */
#define CK_SP_TABLE_LEN (65)
/* operating region, lower clamp. int16_t, mL, 2^-6 scale:
 *   real 50.0, represented 50.0, error +0.000e+00 abs, +0.000e+00 rel */
#define CK_V_SET_MIN_Q9_6 (3200)
/* operating region, upper clamp. int16_t, mL, 2^-6 scale:
 *   real 300.0, represented 300.0, error +0.000e+00 abs, +0.000e+00 rel */
#define CK_V_SET_MAX_Q9_6 (19200)
/* largest slope the host may set. uint16_t, mL/mmHg, 2^-12 scale:
 *   real 5.0, represented 5.0, error +0.000e+00 abs, +0.000e+00 rel */
#define CK_SLOPE_MAX_Q4_12 (20480u)
/* smallest intercept. int16_t, mL, 2^-6 scale:
 *   real 0.0, represented 0.0, error +0.000e+00 abs, +0.000e+00 rel */
#define CK_INTERCEPT_MIN_Q9_6 (0)
/* largest intercept. int16_t, mL, 2^-6 scale:
 *   real 300.0, represented 300.0, error +0.000e+00 abs, +0.000e+00 rel */
#define CK_INTERCEPT_MAX_Q9_6 (19200)
/* fraction bits of the slope. int16_t, bit, exact integer:
 *   real 12.0, represented 12.0, error 0 */
#define CK_SLOPE_FRAC_BITS (12)
/* Kp = -200.5 mV/mL in DAC codes. int16_t, DAC code/mL, 2^-7 scale:
 *   real -164.24960000000002, represented -164.25, error -4.000e-04 abs, +2.435e-06 rel */
#define CK_KP_Q8_7 (-21024)
/* Ki*Ts = -24.8 mV/(mL s) * 2 ms in DAC codes. int16_t, DAC code/(mL tick), 2^-15 scale:
 *   real -0.040632320000000006, represented -0.040618896484375, error +1.342e-05 abs, -3.304e-04 rel */
#define CK_KI_Q0_15 (-1331)
/* e*Ki product (Q.21) to integrator (Q.19). int16_t, bit, exact integer:
 *   real 2.0, represented 2.0, error 0 */
#define CK_KI_SHIFT (2)
/* integrator (Q.19) to output (Q.13). int16_t, bit, exact integer:
 *   real 6.0, represented 6.0, error 0 */
#define CK_INTEG_TO_U_SHIFT (6)
/* fraction bits of the output accumulator. int16_t, bit, exact integer:
 *   real 13.0, represented 13.0, error 0 */
#define CK_U_FRAC_BITS (13)
/* integrator hard limit (CHOICE, bench_params). int32_t, DAC code, 2^-19 scale:
 *   real 2500.0, represented 2500.0, error +0.000e+00 abs, +0.000e+00 rel */
#define CK_INTEG_MAX_Q12_19 (INT32_C(1310720000))
/* valve centre 2407.5 mV. int32_t, DAC code, 2^-13 scale:
 *   real 1972.2240000000002, represented 1972.2239990234375, error -9.766e-07 abs, -4.952e-10 rel */
#define CK_CENTRE_Q13 (INT32_C(16156459))
/* closed centre when disabled. int16_t, DAC code, exact integer:
 *   real 1972.2240000000002, represented 1972.0, error 0 */
#define CK_CENTRE_CODE (1972)
/* saturation threshold, high. int32_t, DAC code (Q13), exact integer:
 *   real 33546240.0, represented 33546240.0, error 0 */
#define CK_U_MAX_Q13 (INT32_C(33546240))
/* full exhaust on over-pressure. int16_t, DAC code, exact integer:
 *   real 0.0, represented 0.0, error 0 */
#define CK_VENT_CODE (0)
/* 5 psi safety limit, rounded up so the vent never fires below it. int16_t, mmHg, 2^-6 scale:
 *   real 258.57462601934606, represented 258.578125, error +3.499e-03 abs, +1.353e-05 rel */
#define CK_P_AIR_LIMIT_Q9_6 (16549)
/* partial-frame timeout. int16_t, tick, exact integer:
 *   real 5.0, represented 5.0, error 0 */
#define CK_RX_TIMEOUT_TICKS (5)
/* power-up curve slope (CHOICE). uint16_t, mL/mmHg, 2^-12 scale:
 *   real 0.8, represented 0.800048828125, error +4.883e-05 abs, +6.104e-05 rel */
#define CK_DEFAULT_SLOPE_Q4_12 (3277u)
/* power-up curve intercept (CHOICE). int16_t, mL, 2^-6 scale:
 *   real 100.0, represented 100.0, error +0.000e+00 abs, +0.000e+00 rel */
#define CK_DEFAULT_INTERCEPT_Q9_6 (6400)
/* controller state at power-up (CHOICE). int16_t, flag, exact integer:
 *   real 0.0, represented 0.0, error 0 */
#define CK_ENABLED_AT_INIT (0)
/* linear-curve entries filled per tick (CHOICE). int16_t, entry/tick, exact integer:
 *   real 5.0, represented 5.0, error 0 */
#define CK_SP_FILL_PER_TICK (5)
/* pressure codes below: sensor fault (the bin holding 0.25 V, CHOICE). int16_t, code, exact integer:
 *   real 51.2, represented 51.0, error 0 */
#define CK_P_CODE_MIN (51)
/* pressure codes above: sensor fault (the bin holding 4.75 V, CHOICE). int16_t, code, exact integer:
 *   real 972.8, represented 972.0, error 0 */
#define CK_P_CODE_MAX (972)
/* deflection codes below: laser at its range end (CHOICE). int16_t, code, exact integer:
 *   real 10.24, represented 10.0, error 0 */
#define CK_DEFL_CODE_MIN (10)
/* deflection codes above: laser at its range end (CHOICE). int16_t, code, exact integer:
 *   real 1013.0, represented 1013.0, error 0 */
#define CK_DEFL_CODE_MAX (1013)
/* an unchanged code for this long is stuck (CHOICE). int16_t, tick, exact integer:
 *   real 250.0, represented 250.0, error 0 */
#define CK_STUCK_TICKS (250)
/* set-point travel that makes an unchanged deflection code stuck (CHOICE). int16_t, mL, 2^-6 scale:
 *   real 5.0, represented 5.0, error +0.000e+00 abs, +0.000e+00 rel */
#define CK_STUCK_DV_Q9_6 (320)

/* Volume table: deflection code j << CK_VOL_TABLE_SHIFT -> volume, Q9.6 mL (ck_tables.c). */
extern const int16_t CK_FLASH ck_vol_table[CK_VOL_TABLE_LEN];
#define CK_VOL_TABLE_MIN_Q9_6 (13)
#define CK_VOL_TABLE_MAX_Q9_6 (25496)

/* CRC-8 (poly 0x07) of each byte value, for the reply and frame checks (ck_tables.c). */
extern const uint8_t CK_FLASH ck_crc8_table[256];

/* Host protocol identifiers (golden/protocol.py; PROTOCOL.md). */
#define CK_PROTOCOL_VERSION (2) /* protocol version (READ_STATE field) */
#define CK_SOF (165u) /* frame start byte */
#define CK_MAX_PAYLOAD (8) /* longest request payload accepted */
#define CK_TXQ_SIZE (128u) /* reply queue bytes */
#define CK_STATE_LEN (29) /* READ_STATE reply payload bytes */
#define CK_NAK_FRAME_LEN (6) /* bytes of one NAK frame */
#define CK_ACK_BIT (128u) /* reply code = request code | ACK_BIT */
#define CK_NAK (255u) /* reply code of a NAK */
#define CK_CMD_SET_CURVE (1) /* request, payload 4 bytes */
#define CK_CMD_SET_ENABLE (2) /* request, payload 1 bytes */
#define CK_CMD_SET_INTEGRATOR (3) /* request, payload 4 bytes */
#define CK_CMD_READ_STATE (4) /* request, payload 0 bytes */
#define CK_CMD_TABLE_BEGIN (16) /* request, payload 0 bytes */
#define CK_CMD_TABLE_ENTRY (17) /* request, payload 3 bytes */
#define CK_CMD_TABLE_COMMIT (18) /* request, payload 0 bytes */
#define CK_CMD_TABLE_ABORT (19) /* request, payload 0 bytes */
#define CK_CMD_READ_TABLE_ENTRY (20) /* request, payload 1 bytes */
#define CK_LEN_SET_CURVE (4) /* request payload length */
#define CK_LEN_SET_ENABLE (1) /* request payload length */
#define CK_LEN_SET_INTEGRATOR (4) /* request payload length */
#define CK_LEN_READ_STATE (0) /* request payload length */
#define CK_LEN_TABLE_BEGIN (0) /* request payload length */
#define CK_LEN_TABLE_ENTRY (3) /* request payload length */
#define CK_LEN_TABLE_COMMIT (0) /* request payload length */
#define CK_LEN_TABLE_ABORT (0) /* request payload length */
#define CK_LEN_READ_TABLE_ENTRY (1) /* request payload length */
#define CK_NAK_BAD_CRC (1) /* NAK reason: bad CRC */
#define CK_NAK_BAD_LENGTH (2) /* NAK reason: bad length */
#define CK_NAK_UNKNOWN_COMMAND (3) /* NAK reason: unknown command */
#define CK_NAK_OUT_OF_RANGE (4) /* NAK reason: out of range */
#define CK_NAK_SEQUENCE_ERROR (5) /* NAK reason: sequence error */
#define CK_NAK_TABLE_INCOMPLETE (6) /* NAK reason: table incomplete */
#define CK_NAK_TABLE_NOT_MONOTONE (7) /* NAK reason: table not monotone */
#define CK_NAK_TIMEOUT (8) /* NAK reason: timeout */
#define CK_NAK_OVERFLOW (9) /* NAK reason: overflow */
#define CK_FLAG_ENABLED (1) /* status flag bit */
#define CK_FLAG_OVERPRESSURE (2) /* status flag bit */
#define CK_FLAG_SAT_HIGH (4) /* status flag bit */
#define CK_FLAG_SAT_LOW (8) /* status flag bit */
#define CK_FLAG_WINDUP_HOLD (16) /* status flag bit */
#define CK_FLAG_INTEG_LIMIT (32) /* status flag bit */
#define CK_FLAG_CURVE_SWAPPED (64) /* status flag bit */
#define CK_FLAG_TABLE_LOADING (128u) /* status flag bit */
#define CK_FLAG_SENSOR_FAULT (256u) /* status flag bit */
#define CK_FAULT_RANGE_FLUID (1) /* sensor fault bit */
#define CK_FAULT_RANGE_AIR (2) /* sensor fault bit */
#define CK_FAULT_RANGE_DEFL (4) /* sensor fault bit */
#define CK_FAULT_STUCK_FLUID (8) /* sensor fault bit */
#define CK_FAULT_STUCK_AIR (16) /* sensor fault bit */
#define CK_FAULT_STUCK_DEFL (32) /* sensor fault bit */
#define CK_FAULT_AIR (18) /* sensor fault bits that blind the over-pressure watch (vent) */
#define CK_CURVE_LINEAR (0) /* curve_kind: filled from slope/intercept */
#define CK_CURVE_TABLE (1) /* curve_kind: loaded table */

#endif /* CK_PARAMS_H */
