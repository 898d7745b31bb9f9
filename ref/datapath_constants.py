"""The fixed-point datapath's constants: the one source of truth for firmware and model.

Turns the physical numbers of ``ref.bench_params`` into the integers the
firmware (``golden/firmware``) and the numba integer model (``ref.int_model``)
compute with, each with its real value, the value its integer represents and
the rounding error. ``golden.header`` renders these into the C header; the
model imports them from here. Formats and the overflow argument for every
variable are in ``docs/datapath.md``.

Never: hard-code a bench number (read ``bench_params``), or round a constant
anywhere but here.

Naming: ``_qM_N`` is a two's-complement (or, for ``uint16_t``, unsigned) value
with M integer and N fractional bits; ``_qN`` where only the fractional bit
count is meaningful (a gain stored on a wider scale).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
import math

import numpy as np

from ref.bench_params import BENCH, STAIRCASE_INTERCEPT_mL, STAIRCASE_SLOPES_mL_per_mmHg, Bench


@dataclass(frozen=True)
class DatapathFormat:
    """Word lengths the datapath is built for. The firmware uses DEFAULT_FORMAT only;
    the model takes others so the error budget can price a change of format."""

    adc_bits: int = 10
    vol_table_shift: int = 4  # volume table: one entry every 2^shift deflection codes
    sp_table_shift: int = 4  # set-point table: one entry every 2^shift fluid-pressure codes
    v_frac_bits: int = 6  # volume, pressure, error: Q9.6 in int16
    slope_frac_bits: int = 12  # slope: Q4.12 in uint16
    dac_bits: int = 12

    @property
    def adc_max(self) -> int:
        return (1 << self.adc_bits) - 1

    @property
    def vol_table_len(self) -> int:
        return (1 << (self.adc_bits - self.vol_table_shift)) + 1

    @property
    def sp_table_len(self) -> int:
        return (1 << (self.adc_bits - self.sp_table_shift)) + 1

    @property
    def dac_max(self) -> int:
        return (1 << self.dac_bits) - 1


DEFAULT_FORMAT = DatapathFormat()

P_CONV_SHIFT = 16  # ADC code -> Q9.6 pressure: (code * gain + offset) >> 16
U_FRAC_BITS = 13  # controller output accumulator, DAC codes Q18.13 in int32
INTEG_FRAC_BITS = 19  # integrator, DAC codes Q12.19 in int32
KP_FRAC_BITS = 7  # Kp in DAC codes per mL, Q8.7 in int16
KI_FRAC_BITS = 15  # Ki*Ts in DAC codes per mL per tick, Q0.15 in int16
RX_TIMEOUT_TICKS = 5  # a partial host frame older than 10 ms is dropped
SLOPE_MAX_mL_per_mmHg = 5.0
INTERCEPT_MIN_mL = 0.0
INTERCEPT_MAX_mL = 300.0
# CHOICE: at power-up the firmware holds the first curve of the paper's staircase
# (0.8 mL/mmHg, 100 mL) and is disabled (closed centre) until the host enables it.
DEFAULT_SLOPE_mL_per_mmHg = STAIRCASE_SLOPES_mL_per_mmHg[0]
DEFAULT_INTERCEPT_mL = STAIRCASE_INTERCEPT_mL
ENABLED_AT_INIT = 0
# CHOICE: the firmware fills a linear curve's staging table inside the tick, this many
# entries per tick (65 = 13 x 5: the curve takes effect 13 ticks, 26 ms, after it
# arrives), so no interrupt ever spends 65 multiplies at once and the worst tick
# stays well inside the 20 % cycle budget on an 8-bit MCU.
SP_FILL_PER_TICK = 5
# CHOICE (sensor supervision, issue 7): a pressure code outside 0.25..4.75 V (the
# transducers' 0.5-4.5 V span with a 0.25 V margin: below -16 mmHg or above 274 mmHg)
# is an open circuit or a failed transducer, never a pressure; a deflection code within
# 1 % of either end of the laser's 0-5 V span (|w| > 49.8 mm) is the laser at its range
# end or an open circuit; a pressure code unchanged for STUCK_TICKS ticks is a frozen
# sensor (the 0.3 mmHg rms noise is about 1 LSB, so a live code changes within a few
# ticks); a deflection code unchanged for STUCK_TICKS while the set point has moved by
# STUCK_DV_mL is a frozen laser (its 0.02 mm noise is 0.2 LSB, so a still membrane may
# legitimately hold its code: only a moving set point makes a frozen code implausible).
P_FAULT_LO_V = 0.25
P_FAULT_HI_V = 4.75
DEFL_FAULT_MARGIN = 0.01  # of the ADC span, at each end
STUCK_TICKS = 250  # 0.5 s: reported within a second
STUCK_DV_mL = 5.0


@dataclass(frozen=True)
class FixedConst:
    """One integer constant: what it stands for and what its rounding costs."""

    name: str
    c_type: str
    value: int
    frac_bits: int
    real: float  # the ideal value, in `unit`, before rounding
    unit: str
    note: str

    @property
    def represented(self) -> float:
        return self.value / float(1 << self.frac_bits) if self.frac_bits >= 0 else float(self.value)

    @property
    def abs_error(self) -> float:
        return self.represented - self.real

    @property
    def rel_error(self) -> float:
        return self.abs_error / self.real if self.real != 0 else 0.0


_C_RANGES = {
    "int16_t": (-(1 << 15), (1 << 15) - 1),
    "uint16_t": (0, (1 << 16) - 1),
    "int32_t": (-(1 << 31), (1 << 31) - 1),
    "uint8_t": (0, 255),
}


def _const(name: str, c_type: str, real: float, frac_bits: int, unit: str, note: str,
           rounding: str = "nearest") -> FixedConst:
    scaled = real * (1 << frac_bits)
    value = (math.ceil(scaled) if rounding == "ceil" else math.floor(scaled) if rounding == "floor"
             else int(round(scaled)))
    lo, hi = _C_RANGES[c_type]
    if not lo <= value <= hi:
        raise ValueError(f"constant {name}: {value} does not fit {c_type} (real {real} {unit}, q{frac_bits})")
    return FixedConst(name, c_type, value, frac_bits, real, unit, note)


def _exact(name: str, c_type: str, value: int, unit: str, note: str) -> FixedConst:
    return FixedConst(name, c_type, value, 0, float(value), unit, note)


@dataclass(frozen=True)
class DatapathConstants:
    fmt: DatapathFormat
    scalars: tuple[FixedConst, ...]
    vol_table_q9_6: np.ndarray  # int16, deflection code j<<shift -> volume
    vol_table_real_mL: np.ndarray  # the membrane model's value at the same codes
    extras: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> int:
        for c in self.scalars:
            if c.name == name:
                return c.value
        raise KeyError(name)

    def as_dict(self) -> dict[str, int]:
        return {c.name: c.value for c in self.scalars}


def adc_code_midpoint_to_phys(code: np.ndarray | float, ch, fmt: DatapathFormat = DEFAULT_FORMAT,
                              bench: Bench = BENCH) -> np.ndarray:
    """Physical value the firmware assigns to an ADC code: the middle of its bin."""
    volts = (np.asarray(code, dtype=float) + 0.5) * bench.converters.adc_vref_V / (1 << fmt.adc_bits)
    return ch.from_volts(volts)


def _pressure_conversion(fmt: DatapathFormat, bench: Bench) -> tuple[FixedConst, FixedConst]:
    ch = bench.converters.fluid
    lsb_V = bench.converters.adc_vref_V / (1 << fmt.adc_bits)
    k_mmHg_per_code = lsb_V / ch.volts_per_unit
    p_at_code0 = float(adc_code_midpoint_to_phys(0, ch, fmt, bench))
    scale = 1 << (fmt.v_frac_bits + P_CONV_SHIFT)
    gain = _const("CK_P_GAIN", "int32_t", k_mmHg_per_code * (1 << fmt.v_frac_bits), P_CONV_SHIFT,
                  "Q9.6 mmHg per ADC code", "pressure per code, scaled by 2^16 before the shift")
    offset_real = p_at_code0 * scale
    # + 2^15: round half up when the >> 16 drops the fraction.
    offset = FixedConst("CK_P_OFFSET", "int32_t", int(round(offset_real)) + (1 << (P_CONV_SHIFT - 1)),
                        P_CONV_SHIFT, p_at_code0 * (1 << fmt.v_frac_bits) + 0.5, "Q9.6 mmHg",
                        "pressure of code 0 (bin middle) plus the rounding half-LSB, scaled by 2^16")
    return gain, offset


def deflection_code_to_w_mm(code: np.ndarray, fmt: DatapathFormat = DEFAULT_FORMAT, bench: Bench = BENCH) -> np.ndarray:
    return adc_code_midpoint_to_phys(code, bench.converters.deflection, fmt, bench)


def fluid_code_to_p_mmHg(code: np.ndarray, fmt: DatapathFormat = DEFAULT_FORMAT, bench: Bench = BENCH) -> np.ndarray:
    return adc_code_midpoint_to_phys(code, bench.converters.fluid, fmt, bench)


def _volume_table(fmt: DatapathFormat, bench: Bench) -> tuple[np.ndarray, np.ndarray]:
    from ref.membrane import volume_coordinate_mL  # the strain-energy model (issue 2)

    codes = np.arange(fmt.vol_table_len, dtype=np.int64) << fmt.vol_table_shift
    real = np.asarray(volume_coordinate_mL(deflection_code_to_w_mm(codes, fmt, bench), bench.membrane), dtype=float)
    q = np.round(real * (1 << fmt.v_frac_bits))
    if q.max() > 32767 or q.min() < -32768:
        raise ValueError(f"volume table does not fit Q9.6: {real.min():.1f}..{real.max():.1f} mL")
    if np.any(np.diff(q) < 0):
        raise ValueError("volume table is not monotone in deflection")
    return q.astype(np.int16), real


@lru_cache(maxsize=16)
def build_constants(fmt: DatapathFormat = DEFAULT_FORMAT, bench: Bench = BENCH) -> DatapathConstants:
    """All datapath integers for one format. Cached: the bench and format are frozen."""
    ctl, conv = bench.controller, bench.converters
    vq = 1 << fmt.v_frac_bits
    dac_codes_per_mV = (1 << fmt.dac_bits) / conv.dac_full_scale_mV
    gain, offset = _pressure_conversion(fmt, bench)
    integ_shift = fmt.v_frac_bits + KI_FRAC_BITS - INTEG_FRAC_BITS
    u_from_integ_shift = INTEG_FRAC_BITS - U_FRAC_BITS
    assert fmt.v_frac_bits + KP_FRAC_BITS == U_FRAC_BITS, "P term must land in the output format"
    s: list[FixedConst] = [
        _exact("CK_ADC_BITS", "int16_t", fmt.adc_bits, "bit", "ADC resolution"),
        _exact("CK_ADC_MAX", "int16_t", fmt.adc_max, "code", "largest ADC code"),
        _exact("CK_DAC_MAX", "int16_t", fmt.dac_max, "code", "largest DAC code"),
        _exact("CK_V_FRAC_BITS", "int16_t", fmt.v_frac_bits, "bit", "fraction bits of volume/pressure/error"),
        _exact("CK_P_CONV_SHIFT", "int16_t", P_CONV_SHIFT, "bit", "shift after the pressure multiply"),
        gain,
        offset,
        _exact("CK_VOL_TABLE_SHIFT", "int16_t", fmt.vol_table_shift, "bit", "deflection codes per volume entry = 2^shift"),
        _exact("CK_VOL_TABLE_LEN", "int16_t", fmt.vol_table_len, "entry", "volume table entries"),
        _exact("CK_SP_TABLE_SHIFT", "int16_t", fmt.sp_table_shift, "bit", "pressure codes per set-point entry = 2^shift"),
        _exact("CK_SP_TABLE_LEN", "int16_t", fmt.sp_table_len, "entry", "set-point table entries"),
        _const("CK_V_SET_MIN_Q9_6", "int16_t", ctl.v_set_min_mL, fmt.v_frac_bits, "mL", "operating region, lower clamp"),
        _const("CK_V_SET_MAX_Q9_6", "int16_t", ctl.v_set_max_mL, fmt.v_frac_bits, "mL", "operating region, upper clamp"),
        _const("CK_SLOPE_MAX_Q4_12", "uint16_t", SLOPE_MAX_mL_per_mmHg, fmt.slope_frac_bits, "mL/mmHg",
               "largest slope the host may set"),
        _const("CK_INTERCEPT_MIN_Q9_6", "int16_t", INTERCEPT_MIN_mL, fmt.v_frac_bits, "mL", "smallest intercept"),
        _const("CK_INTERCEPT_MAX_Q9_6", "int16_t", INTERCEPT_MAX_mL, fmt.v_frac_bits, "mL", "largest intercept"),
        _exact("CK_SLOPE_FRAC_BITS", "int16_t", fmt.slope_frac_bits, "bit", "fraction bits of the slope"),
        _const("CK_KP_Q8_7", "int16_t", ctl.kp_mV_per_mL * dac_codes_per_mV, KP_FRAC_BITS, "DAC code/mL",
               "Kp = -200.5 mV/mL in DAC codes"),
        _const("CK_KI_Q0_15", "int16_t", ctl.ki_mV_per_mL_s * ctl.ts_s * dac_codes_per_mV, KI_FRAC_BITS,
               "DAC code/(mL tick)", "Ki*Ts = -24.8 mV/(mL s) * 2 ms in DAC codes"),
        _exact("CK_KI_SHIFT", "int16_t", integ_shift, "bit", "e*Ki product (Q.21) to integrator (Q.19)"),
        _exact("CK_INTEG_TO_U_SHIFT", "int16_t", u_from_integ_shift, "bit", "integrator (Q.19) to output (Q.13)"),
        _exact("CK_U_FRAC_BITS", "int16_t", U_FRAC_BITS, "bit", "fraction bits of the output accumulator"),
        _const("CK_INTEG_MAX_Q12_19", "int32_t", ctl.integrator_limit_codes, INTEG_FRAC_BITS, "DAC code",
               "integrator hard limit (CHOICE, bench_params)"),
        _const("CK_CENTRE_Q13", "int32_t", ctl.valve_centre_mV * dac_codes_per_mV, U_FRAC_BITS, "DAC code",
               "valve centre 2407.5 mV"),
        _const("CK_CENTRE_CODE", "int16_t", ctl.valve_centre_mV * dac_codes_per_mV, 0, "DAC code",
               "closed centre when disabled"),
        _exact("CK_U_MAX_Q13", "int32_t", fmt.dac_max << U_FRAC_BITS, "DAC code (Q13)", "saturation threshold, high"),
        _exact("CK_VENT_CODE", "int16_t", ctl.vent_dac_code, "DAC code", "full exhaust on over-pressure"),
        _const("CK_P_AIR_LIMIT_Q9_6", "int16_t", ctl.p_air_limit_mmHg, fmt.v_frac_bits, "mmHg",
               "5 psi safety limit, rounded up so the vent never fires below it", rounding="ceil"),
        _exact("CK_RX_TIMEOUT_TICKS", "int16_t", RX_TIMEOUT_TICKS, "tick", "partial-frame timeout"),
        _const("CK_DEFAULT_SLOPE_Q4_12", "uint16_t", DEFAULT_SLOPE_mL_per_mmHg, fmt.slope_frac_bits, "mL/mmHg",
               "power-up curve slope (CHOICE)"),
        _const("CK_DEFAULT_INTERCEPT_Q9_6", "int16_t", DEFAULT_INTERCEPT_mL, fmt.v_frac_bits, "mL",
               "power-up curve intercept (CHOICE)"),
        _exact("CK_ENABLED_AT_INIT", "int16_t", ENABLED_AT_INIT, "flag", "controller state at power-up (CHOICE)"),
        _exact("CK_SP_FILL_PER_TICK", "int16_t", SP_FILL_PER_TICK, "entry/tick",
               "linear-curve entries filled per tick (CHOICE)"),
        _const("CK_P_CODE_MIN", "int16_t", P_FAULT_LO_V / conv.adc_vref_V * (1 << fmt.adc_bits), 0, "code",
               "pressure codes below: sensor fault (the bin holding 0.25 V, CHOICE)", rounding="floor"),
        _const("CK_P_CODE_MAX", "int16_t", P_FAULT_HI_V / conv.adc_vref_V * (1 << fmt.adc_bits), 0, "code",
               "pressure codes above: sensor fault (the bin holding 4.75 V, CHOICE)", rounding="floor"),
        _const("CK_DEFL_CODE_MIN", "int16_t", DEFL_FAULT_MARGIN * (1 << fmt.adc_bits), 0, "code",
               "deflection codes below: laser at its range end (CHOICE)"),
        _exact("CK_DEFL_CODE_MAX", "int16_t", fmt.adc_max - int(round(DEFL_FAULT_MARGIN * (1 << fmt.adc_bits))),
               "code", "deflection codes above: laser at its range end (CHOICE)"),
        _exact("CK_STUCK_TICKS", "int16_t", STUCK_TICKS, "tick", "an unchanged code for this long is stuck (CHOICE)"),
        _const("CK_STUCK_DV_Q9_6", "int16_t", STUCK_DV_mL, fmt.v_frac_bits, "mL",
               "set-point travel that makes an unchanged deflection code stuck (CHOICE)"),
    ]
    vol_q, vol_real = _volume_table(fmt, bench)
    return DatapathConstants(fmt=fmt, scalars=tuple(s), vol_table_q9_6=vol_q, vol_table_real_mL=vol_real,
                             extras={"v_lsb_mL": 1.0 / vq, "dac_codes_per_mV": dac_codes_per_mV})
