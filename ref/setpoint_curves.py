"""Set-point (compliance) curves, host side: physical curves -> the firmware's 65-entry Q9.6 table.

Holds the curve kinds (``LinearCurve``, the paper's; ``ArctanCurve``,
Langewouters et al. 1984; ``ExponentialCurve``; ``PointsCurve``, a measured
P-V table; ``Q96TableCurve``, a table as the firmware holds it), their
float set point ``v_set_mL`` (used by the float controller), their firmware
table ``table_q9_6``, the table validator the firmware's commit rule implies
(``validate_table``), and the strict loaders ``curve_from_dict`` /
``load_curve_file``.

The table (docs/datapath.md "Set-point table"): entry ``j`` is the set point
at fluid-pressure ADC code ``j << CK_SP_TABLE_SHIFT``, the pressure taken at
the middle of that code's bin (``fluid_code_to_p_mmHg``); int16 Q9.6 mL;
every entry of a loaded (nonlinear) table inside 50-300 mL and the table
non-decreasing. Rounding: CHOICE: nearest, half up (``floor(64*v + 0.5)``),
the kit's convention.

Never: talk to the firmware or frame host commands (the host protocol does),
or hard-code a bench or datapath number (``bench_params``, ``datapath_constants``).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import MISSING, asdict, dataclass, fields
from pathlib import Path
from typing import ClassVar

import numpy as np

from ref.bench_params import BENCH
from ref.datapath_constants import (DEFAULT_FORMAT, INTERCEPT_MAX_mL, INTERCEPT_MIN_mL, P_CONV_SHIFT,
                                    SLOPE_MAX_mL_per_mmHg, DatapathFormat, build_constants, fluid_code_to_p_mmHg)
from ref.errors import KitError
from ref.user_values import finite_float, parse_json_text, short_value

V_SET_MIN_mL = BENCH.controller.v_set_min_mL
V_SET_MAX_mL = BENCH.controller.v_set_max_mL
P_OP_MIN_mmHg = BENCH.controller.p_operating_min_mmHg
P_OP_MAX_mmHg = BENCH.controller.p_operating_max_mmHg
_INT16 = (-(1 << 15), (1 << 15) - 1)


def table_codes(fmt: DatapathFormat = DEFAULT_FORMAT) -> np.ndarray:
    """The fluid-pressure ADC code of every table entry (the last one is 1024, one past the ADC)."""
    return np.arange(fmt.sp_table_len, dtype=np.int64) << fmt.sp_table_shift


def table_pressures_mmHg(fmt: DatapathFormat = DEFAULT_FORMAT) -> np.ndarray:
    """Pressure at each entry: the middle of its code's bin."""
    return np.asarray(fluid_code_to_p_mmHg(table_codes(fmt), fmt), dtype=float)


def _round_q(x: np.ndarray, frac_bits: int) -> np.ndarray:
    return np.floor(np.asarray(x, dtype=float) * (1 << frac_bits) + 0.5).astype(np.int64)


def _region_q(fmt: DatapathFormat) -> tuple[int, int]:
    c = build_constants(fmt)
    return c["CK_V_SET_MIN_Q9_6"], c["CK_V_SET_MAX_Q9_6"]


def _num(value: object, key: str, *, positive: bool = False) -> float:
    """A finite real number (not a bool), or KitError naming the key."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise KitError(f"must be a number, got {type(value).__name__}", field=key, value=value)
    x = finite_float(value)
    if x is None:  # nan, inf, or an integer beyond a double (float() would overflow)
        raise KitError("must be finite" if isinstance(value, (float, np.floating)) else
                       "out of range (beyond a double)", field=key, value=short_value(value))
    if positive and x <= 0:
        raise KitError("must be positive", field=key, value=short_value(value))
    return x


def _set_floats(obj: object, **values: float) -> None:
    for k, v in values.items():
        object.__setattr__(obj, k, v)


class SetpointCurve:
    """A set-point curve V_set(P). Subclasses give ``v_model_mL`` (unclipped) and ``formula``."""

    kind: ClassVar[str] = ""
    formula: ClassVar[str] = ""

    def v_model_mL(self, p_mmHg: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def compliance_mL_per_mmHg(self, p_mmHg: np.ndarray) -> np.ndarray:
        """dV/dP of the unclipped model (central difference unless a subclass knows it)."""
        p = np.asarray(p_mmHg, dtype=float)
        h = 1e-3
        return (self.v_model_mL(p + h) - self.v_model_mL(p - h)) / (2 * h)

    def v_set_mL(self, p_mmHg: np.ndarray | float) -> np.ndarray:
        """The set point the float controller uses: the model clipped to the 50-300 mL region."""
        return np.clip(self.v_model_mL(np.asarray(p_mmHg, dtype=float)), V_SET_MIN_mL, V_SET_MAX_mL)

    def table_q9_6(self, fmt: DatapathFormat = DEFAULT_FORMAT) -> np.ndarray:
        """65 int16 Q9.6 entries, ``v_set_mL`` at the entries' pressures, rounded to nearest."""
        lo, hi = _region_q(fmt)
        q = np.clip(_round_q(self.v_set_mL(table_pressures_mmHg(fmt)), fmt.v_frac_bits), lo, hi)
        return validate_table(q.astype(np.int16), source=f"{self.kind} curve", fmt=fmt)

    def to_dict(self) -> dict:
        """The config dict ``curve_from_dict`` reads back to an equal curve."""
        return {"kind": self.kind, **{k: _jsonable(v) for k, v in asdict(self).items()}}  # type: ignore[call-overload]

    def describe(self, fmt: DatapathFormat = DEFAULT_FORMAT) -> dict:
        """Parameters plus what a report prints: formula, set point and compliance over the region."""
        p = np.array([50.0, 100.0, 150.0, 200.0, 250.0])
        tab = self.table_q9_6(fmt)
        return {
            **self.to_dict(),
            "formula": self.formula,
            "v_set_mL_at_mmHg": {f"{x:g}": round(float(v), 3) for x, v in zip(p, self.v_set_mL(p))},
            "compliance_mL_per_mmHg_at_mmHg": {f"{x:g}": round(float(c), 4)
                                              for x, c in zip(p, self.compliance_mL_per_mmHg(p))},
            "table_min_mL": float(tab.min()) / (1 << fmt.v_frac_bits),
            "table_max_mL": float(tab.max()) / (1 << fmt.v_frac_bits),
        }


def _jsonable(v: object) -> object:
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    return v


@dataclass(frozen=True)
class LinearCurve(SetpointCurve):
    """The paper's curve, ``V = intercept + slope * P``, within the host's ranges."""

    slope_mL_per_mmHg: float
    intercept_mL: float
    kind: ClassVar[str] = "linear"
    formula: ClassVar[str] = "V = intercept_mL + slope_mL_per_mmHg * P"

    def __post_init__(self) -> None:
        s = _num(self.slope_mL_per_mmHg, "slope_mL_per_mmHg")
        b = _num(self.intercept_mL, "intercept_mL")
        object.__setattr__(self, "slope_mL_per_mmHg", s)
        object.__setattr__(self, "intercept_mL", b)
        if not 0.0 <= s <= SLOPE_MAX_mL_per_mmHg:
            raise KitError(f"slope outside the host range 0..{SLOPE_MAX_mL_per_mmHg:g} mL/mmHg",
                           field="slope_mL_per_mmHg", value=self.slope_mL_per_mmHg)
        if not INTERCEPT_MIN_mL <= b <= INTERCEPT_MAX_mL:
            raise KitError(f"intercept outside the host range {INTERCEPT_MIN_mL:g}..{INTERCEPT_MAX_mL:g} mL",
                           field="intercept_mL", value=self.intercept_mL)

    def v_model_mL(self, p_mmHg: np.ndarray) -> np.ndarray:
        return self.intercept_mL + self.slope_mL_per_mmHg * np.asarray(p_mmHg, dtype=float)

    def compliance_mL_per_mmHg(self, p_mmHg: np.ndarray) -> np.ndarray:
        return np.full(np.shape(p_mmHg), float(self.slope_mL_per_mmHg))

    def slope_q4_12(self, fmt: DatapathFormat = DEFAULT_FORMAT) -> int:
        """The slope the host sends. CHOICE: Python ``round`` (half even), as
        ``datapath_constants`` rounds every constant."""
        return int(round(self.slope_mL_per_mmHg * (1 << fmt.slope_frac_bits)))

    def intercept_q9_6(self, fmt: DatapathFormat = DEFAULT_FORMAT) -> int:
        return int(round(self.intercept_mL * (1 << fmt.v_frac_bits)))

    def firmware_table_q9_6(self, fmt: DatapathFormat = DEFAULT_FORMAT) -> np.ndarray:
        """The staging table the firmware fills itself from ``slope_q4_12``/``intercept_q9_6``
        (docs/datapath.md), integer for integer:

        ``T[j] = sat16(intercept_q9_6 + (((int32)slope_q4_12 * p_q9_6(j << S) + 2^(N-1)) >> N))``,
        ``p_q9_6(c) = (c * CK_P_GAIN + CK_P_OFFSET) >> 16``, N = slope fraction bits.

        Unlike ``table_q9_6`` it is NOT clipped to 50-300 mL (the firmware clamps
        after interpolating) and it uses the quantised slope, intercept and
        pressure, so it differs from the exact line by up to
        ``0.5 + slope*(0.5 + |P|*gain_err) + |P|*|slope_err|*64 + |intercept_err|*64`` LSB.
        """
        c = build_constants(fmt)
        codes = table_codes(fmt)
        p_q = (codes * c["CK_P_GAIN"] + c["CK_P_OFFSET"]) >> P_CONV_SHIFT  # arithmetic shift, int64
        assert np.all(np.abs(codes * c["CK_P_GAIN"] + c["CK_P_OFFSET"]) < (1 << 31)), "int32 pressure product"
        assert np.all((p_q >= _INT16[0]) & (p_q <= _INT16[1])), "p_q9_6 fits int16"
        n = fmt.slope_frac_bits
        prod = self.slope_q4_12(fmt) * p_q  # (int32) slope * p: |20480 * 18627| < 2^31
        assert np.all(np.abs(prod) < (1 << 31))
        t = self.intercept_q9_6(fmt) + ((prod + (1 << (n - 1))) >> n)
        return np.clip(t, *_INT16).astype(np.int16)


@dataclass(frozen=True)
class ArctanCurve(SetpointCurve):
    """Langewouters et al. (1984)'s arctangent model of the aorta's pressure-volume (there:
    area) relation, ``V = v0 + Vm*(1/2 + arctan((P - P0)/P1)/pi)``: compliance peaks at
    P0 (``Vm/(pi*P1)``) and halves at ``P0 +- P1``, so the vessel stiffens at high pressure.
    ``v0_mL`` (an addition to their three parameters) shifts the curve into the chamber's
    50-300 mL region. Defaults: see ``default_arctan``."""

    vm_mL: float
    p0_mmHg: float
    p1_mmHg: float
    v0_mL: float = 0.0
    kind: ClassVar[str] = "arctan"
    formula: ClassVar[str] = "V = v0_mL + vm_mL * (1/2 + arctan((P - p0_mmHg) / p1_mmHg) / pi)"

    def __post_init__(self) -> None:
        _set_floats(self, vm_mL=_num(self.vm_mL, "vm_mL", positive=True), p0_mmHg=_num(self.p0_mmHg, "p0_mmHg"),
                    p1_mmHg=_num(self.p1_mmHg, "p1_mmHg", positive=True), v0_mL=_num(self.v0_mL, "v0_mL"))

    def v_model_mL(self, p_mmHg: np.ndarray) -> np.ndarray:
        x = (np.asarray(p_mmHg, dtype=float) - self.p0_mmHg) / self.p1_mmHg
        return self.v0_mL + self.vm_mL * (0.5 + np.arctan(x) / np.pi)

    def compliance_mL_per_mmHg(self, p_mmHg: np.ndarray) -> np.ndarray:
        x = (np.asarray(p_mmHg, dtype=float) - self.p0_mmHg) / self.p1_mmHg
        return self.vm_mL / (np.pi * self.p1_mmHg * (1.0 + x * x))

    @classmethod
    def through(cls, p0_mmHg: float, p1_mmHg: float, p_lo_mmHg: float = P_OP_MIN_mmHg,
                v_lo_mL: float = V_SET_MIN_mL, p_hi_mmHg: float = P_OP_MAX_mmHg,
                v_hi_mL: float = V_SET_MAX_mL) -> "ArctanCurve":
        """The curve of shape (P0, P1) through (p_lo, v_lo) and (p_hi, v_hi): Vm and v0 solved."""
        g = lambda p: 0.5 + math.atan((p - p0_mmHg) / p1_mmHg) / math.pi  # noqa: E731
        vm = (v_hi_mL - v_lo_mL) / (g(p_hi_mmHg) - g(p_lo_mmHg))
        return cls(vm_mL=vm, p0_mmHg=p0_mmHg, p1_mmHg=p1_mmHg, v0_mL=v_lo_mL - vm * g(p_lo_mmHg))


@dataclass(frozen=True)
class ExponentialCurve(SetpointCurve):
    """Exponential pressure-dependent compliance, ``C(P) = (dv/p_ref) * exp(-P/p_ref)``, the
    stiffening law of nonlinear (pressure-dependent-compliance) windkessel models; its
    volume is the integral ``V = v0 + dv*(1 - exp(-P/p_ref))``: ``v0`` at 0 mmHg, rising by
    at most ``dv``, compliance falling by e every ``p_ref``. Defaults: ``default_exponential``."""

    v0_mL: float
    dv_mL: float
    p_ref_mmHg: float
    kind: ClassVar[str] = "exponential"
    formula: ClassVar[str] = "V = v0_mL + dv_mL * (1 - exp(-P / p_ref_mmHg))"

    def __post_init__(self) -> None:
        _set_floats(self, v0_mL=_num(self.v0_mL, "v0_mL"), dv_mL=_num(self.dv_mL, "dv_mL", positive=True),
                    p_ref_mmHg=_num(self.p_ref_mmHg, "p_ref_mmHg", positive=True))

    def v_model_mL(self, p_mmHg: np.ndarray) -> np.ndarray:
        return self.v0_mL + self.dv_mL * -np.expm1(-np.asarray(p_mmHg, dtype=float) / self.p_ref_mmHg)

    def compliance_mL_per_mmHg(self, p_mmHg: np.ndarray) -> np.ndarray:
        return self.dv_mL / self.p_ref_mmHg * np.exp(-np.asarray(p_mmHg, dtype=float) / self.p_ref_mmHg)

    @classmethod
    def through(cls, p_ref_mmHg: float, p_lo_mmHg: float = P_OP_MIN_mmHg, v_lo_mL: float = V_SET_MIN_mL,
                p_hi_mmHg: float = P_OP_MAX_mmHg, v_hi_mL: float = V_SET_MAX_mL) -> "ExponentialCurve":
        g = lambda p: -math.expm1(-p / p_ref_mmHg)  # noqa: E731
        dv = (v_hi_mL - v_lo_mL) / (g(p_hi_mmHg) - g(p_lo_mmHg))
        return cls(v0_mL=v_lo_mL - dv * g(p_lo_mmHg), dv_mL=dv, p_ref_mmHg=p_ref_mmHg)


@dataclass(frozen=True)
class PointsCurve(SetpointCurve):
    """A measured or designed curve given as (P, V) points, linearly interpolated.

    CHOICE: outside the given pressures the end values are held (clamping, as
    ``np.interp``), and the points must cover the 50-250 mmHg operating region,
    so clamping only acts where the loop does not operate; the 65 entries
    reach -32..291 mmHg and refusing extrapolation would refuse every real file.
    """

    p_mmHg: tuple[float, ...]
    v_mL: tuple[float, ...]
    kind: ClassVar[str] = "points"
    formula: ClassVar[str] = "V = linear interpolation of the points, end values held outside them"

    def __post_init__(self) -> None:
        p = tuple(_num(x, f"p_mmHg[{i}]") for i, x in enumerate(self.p_mmHg))
        v = tuple(_num(x, f"v_mL[{i}]") for i, x in enumerate(self.v_mL))
        object.__setattr__(self, "p_mmHg", p)
        object.__setattr__(self, "v_mL", v)
        if len(p) != len(v):
            raise KitError(f"{len(p)} pressures but {len(v)} volumes", field="v_mL")
        if len(p) < 2:
            raise KitError("needs at least two points", field="p_mmHg")
        for i in range(1, len(p)):
            if p[i] <= p[i - 1]:
                raise KitError(f"point {i + 1}: pressure {p[i]:g} mmHg is not above the previous {p[i - 1]:g}",
                               field="p_mmHg", value=p[i])
            if v[i] < v[i - 1]:
                raise KitError(f"point {i + 1}: volume {v[i]:g} mL falls below the previous {v[i - 1]:g} "
                               f"(a set-point curve must be non-decreasing)", field="v_mL", value=v[i])
        if p[0] > P_OP_MIN_mmHg or p[-1] < P_OP_MAX_mmHg:
            raise KitError(f"points cover {p[0]:g}..{p[-1]:g} mmHg; they must cover the "
                           f"{P_OP_MIN_mmHg:g}-{P_OP_MAX_mmHg:g} mmHg operating region", field="p_mmHg",
                           value=[p[0], p[-1]])

    def v_model_mL(self, p_mmHg: np.ndarray) -> np.ndarray:
        return np.interp(np.asarray(p_mmHg, dtype=float), self.p_mmHg, self.v_mL)

    def compliance_mL_per_mmHg(self, p_mmHg: np.ndarray) -> np.ndarray:
        p = np.asarray(p_mmHg, dtype=float)
        pp, vv = np.asarray(self.p_mmHg), np.asarray(self.v_mL)
        slopes = np.diff(vv) / np.diff(pp)
        k = np.clip(np.searchsorted(pp, p, side="right") - 1, 0, len(slopes) - 1)
        return np.where((p < pp[0]) | (p > pp[-1]), 0.0, slopes[k])


@dataclass(frozen=True)
class Q96TableCurve(SetpointCurve):
    """A table exactly as the firmware holds it (65 int16 Q9.6 entries, validated);
    ``v_set_mL`` is the firmware's lookup in float (interpolation over codes)."""

    entries_q9_6: tuple[int, ...]
    kind: ClassVar[str] = "q9_6_table"
    formula: ClassVar[str] = "V = the firmware table, interpolated linearly over the fluid-pressure code"

    def __post_init__(self) -> None:
        q = validate_table(self.entries_q9_6, source=None)
        object.__setattr__(self, "entries_q9_6", tuple(int(x) for x in q))

    def v_model_mL(self, p_mmHg: np.ndarray) -> np.ndarray:
        fmt = DEFAULT_FORMAT
        ch = BENCH.converters.fluid
        lsb_V = BENCH.converters.adc_vref_V / (1 << fmt.adc_bits)
        code = (ch.to_volts(np.asarray(p_mmHg, dtype=float)) / lsb_V) - 0.5  # bin middle -> code
        return np.interp(code, table_codes(fmt), np.asarray(self.entries_q9_6, dtype=float) / (1 << fmt.v_frac_bits))

    def table_q9_6(self, fmt: DatapathFormat = DEFAULT_FORMAT) -> np.ndarray:
        if fmt != DEFAULT_FORMAT:
            raise KitError("a Q9.6 table is only defined for the default datapath format", field="fmt")
        return np.asarray(self.entries_q9_6, dtype=np.int16)


# CHOICE (defaults): P0 = 90 mmHg puts the peak compliance at the loop's mean pressure
# (about 85-100 mmHg for the bench's orifice and pump); P1 = 50 mmHg lets compliance
# fall to 1/(1 + (160/50)^2) = 9 % of the peak at 250 mmHg -- a physiological, stiffening
# aorta-like shape; Vm and v0 then make V(50 mmHg) = 50 mL and V(250 mmHg) = 300 mL, the
# corners of the operating region (Vm = 404 mL, v0 = -65 mL, C = 1.6 / 2.6 / 0.2 mL/mmHg
# at 50 / 90 / 250 mmHg; mean 1.25 mL/mmHg, inside the paper's 0.8-2.0 staircase).
DEFAULT_ARCTAN_P0_mmHg = 90.0
DEFAULT_ARCTAN_P1_mmHg = 50.0
# CHOICE: p_ref = 150 mmHg: compliance falls 3.8x from 50 to 250 mmHg (2.3 -> 0.6 mL/mmHg),
# through the same two corners.
DEFAULT_EXP_P_REF_mmHg = 150.0


def default_arctan() -> ArctanCurve:
    return ArctanCurve.through(DEFAULT_ARCTAN_P0_mmHg, DEFAULT_ARCTAN_P1_mmHg)


def default_exponential() -> ExponentialCurve:
    return ExponentialCurve.through(DEFAULT_EXP_P_REF_mmHg)


# ---------------------------------------------------------------- table validation

def validate_table(entries_q9_6: object, source: str | Path | None = None,
                   fmt: DatapathFormat = DEFAULT_FORMAT) -> np.ndarray:
    """The firmware's commit rule for a loaded table: int16 array, or KitError naming the entry.

    Refuses a wrong length, an entry that cannot be represented (not a number,
    non-integer, non-finite, outside int16), an entry outside the 50-300 mL
    operating region (CK_V_SET_MIN_Q9_6..CK_V_SET_MAX_Q9_6), and a decrease.
    """
    src = str(source) if source is not None else None
    if isinstance(entries_q9_6, (str, bytes, dict)) or not hasattr(entries_q9_6, "__len__"):
        raise KitError(f"a table must be a sequence of {fmt.sp_table_len} integers, got "
                       f"{type(entries_q9_6).__name__}", file=src, field="entries_q9_6")
    arr = np.asarray(entries_q9_6, dtype=object)
    if arr.ndim != 1:
        raise KitError(f"a table must be one-dimensional, got shape {arr.shape}", file=src, field="entries_q9_6")
    if len(arr) != fmt.sp_table_len:
        raise KitError(f"has {len(arr)} entries, the firmware table has {fmt.sp_table_len}", file=src,
                       field="entries_q9_6", value=len(arr))
    lo, hi = _region_q(fmt)
    one = 1 << fmt.v_frac_bits
    p = table_pressures_mmHg(fmt)
    out = np.zeros(len(arr), dtype=np.int64)

    def fail(j: int, why: str, value: object) -> KitError:
        err = KitError(f"entry {j} (p = {p[j]:.1f} mmHg): {why}", file=src, field="entries_q9_6", value=value)
        err.entry = j  # type: ignore[attr-defined]
        return err

    for j, x in enumerate(arr):
        if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.integer, np.floating)):
            raise fail(j, f"{x!r} is not a number", x)
        xf = finite_float(x)
        if xf is None:  # nan, inf, or an integer beyond a double (float() would overflow)
            why = "does not fit int16" if isinstance(x, (int, np.integer)) else "is not finite"
            raise fail(j, f"{short_value(x)!r} {why}", short_value(x))
        if isinstance(x, (float, np.floating)) and not xf.is_integer():
            raise fail(j, f"{x!r} is not an integer Q9.6 value", x)
        xi = int(x)
        if not _INT16[0] <= xi <= _INT16[1]:
            raise fail(j, f"{xi} does not fit int16 ({_INT16[0]}..{_INT16[1]})", x)
        v = xi / one
        if xi < lo:
            raise fail(j, f"{v:.2f} mL is below the {lo / one:g} mL operating region", x)
        if xi > hi:
            raise fail(j, f"{v:.2f} mL is above the {hi / one:g} mL operating region", x)
        if j > 0 and xi < out[j - 1]:
            raise fail(j, f"{v:.2f} mL is below entry {j - 1}'s {out[j - 1] / one:.2f} mL: the table must be "
                          "non-decreasing", x)
        out[j] = xi
    return out.astype(np.int16)


# ---------------------------------------------------------------- loading

CURVE_KINDS: dict[str, type[SetpointCurve]] = {
    c.kind: c for c in (LinearCurve, ArctanCurve, ExponentialCurve, PointsCurve, Q96TableCurve)
}
_META_KEYS = {"kind", "name", "notes"}  # free-text keys a curve file may carry


def _param_keys(cls: type[SetpointCurve]) -> list[str]:
    return [f.name for f in fields(cls)]  # type: ignore[arg-type]


def curve_from_dict(d: object, source: str | Path = "<dict>") -> SetpointCurve:
    """Build a curve from a config dict: ``{"kind": "arctan", "vm_mL": ..., ...}``.

    Every parameter of the kind without a default is required; an unknown kind or key, a wrong
    type or an out-of-range value is a KitError naming source, key and value.
    """
    src = str(source)
    if not isinstance(d, dict):
        raise KitError(f"a curve must be an object, got {type(d).__name__}", file=src)
    kind = d.get("kind")
    if not isinstance(kind, str) or kind not in CURVE_KINDS:
        raise KitError(f"unknown curve kind (expected one of {', '.join(CURVE_KINDS)})", file=src, field="kind",
                       value=kind)
    cls = CURVE_KINDS[kind]
    keys = _param_keys(cls)
    for k, v in d.items():
        if k not in keys and k not in _META_KEYS:
            raise KitError(f"unknown key for a {kind} curve (expected {', '.join(keys)})", file=src, field=str(k),
                           value=short_value(v))
        if k in ("name", "notes") and not isinstance(v, str):
            raise KitError("must be text", file=src, field=k, value=short_value(v))
    optional = {f.name for f in fields(cls) if f.default is not MISSING}  # type: ignore[arg-type]
    missing = [k for k in keys if k not in d and k not in optional]
    if missing:
        raise KitError(f"missing key(s) for a {kind} curve: {', '.join(missing)}", file=src, field=missing[0])
    args = {}
    for k in keys:
        if k not in d:
            continue
        v = d[k]
        if cls in (PointsCurve, Q96TableCurve):
            if not isinstance(v, list):
                raise KitError("must be a list of numbers", file=src, field=k, value=v)
            v = tuple(v)
        else:
            try:
                v = _num(v, k)
            except KitError as exc:
                raise KitError(exc.message, file=src, field=k, value=exc.value) from None
        args[k] = v
    try:
        return cls(**args)
    except KitError as exc:
        raise KitError(exc.message, file=src, field=exc.field, value=exc.value) from None


def load_curve_file(path: str | Path) -> SetpointCurve:
    """A curve file: ``.json`` (a config dict, any kind) or ``.csv`` (header ``p_mmHg,v_mL``,
    one point a row; see ``PointsCurve`` for the range rule). Rows counted from 1."""
    path = Path(path)
    if not path.is_file():
        raise KitError("curve file not found", file=path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise KitError(f"not UTF-8 text (byte {exc.start})", file=path) from None
    suffix = path.suffix.lower()
    if suffix == ".json":
        return curve_from_dict(parse_json_text(text, path), source=path)
    if suffix == ".csv":
        return _points_from_csv(text, path)
    raise KitError(f"unknown curve file suffix '{path.suffix}' (expected .json or .csv)", file=path)


def save_curve_file(curve: SetpointCurve, path: str | Path, name: str | None = None) -> None:
    """Write a curve's config as JSON (atomic); ``load_curve_file`` reads it back equal."""
    from ref.atomic import write_json

    path = Path(path)
    if path.suffix.lower() != ".json":
        raise KitError("a curve is saved as .json", file=path)
    d = curve.to_dict()
    if name is not None:
        d["name"] = name
    write_json(path, d)


def _points_from_csv(text: str, path: Path) -> PointsCurve:
    try:
        rows = [r for r in csv.reader(io.StringIO(text, newline="")) if r and any(c.strip() for c in r)]
    except csv.Error as exc:
        raise KitError(f"CSV syntax error: {exc}", file=path) from None
    if not rows:
        raise KitError("empty file", file=path)
    header = [c.strip() for c in rows[0]]
    if header != ["p_mmHg", "v_mL"]:
        raise KitError("header must be exactly 'p_mmHg,v_mL'", file=path, field="header", value=",".join(header))
    p: list[float] = []
    v: list[float] = []
    for i, r in enumerate(rows[1:], start=1):
        if len(r) != 2:
            raise KitError(f"{len(r)} fields, expected 2", file=path, row=i)
        for name, cell, dest in (("p_mmHg", r[0], p), ("v_mL", r[1], v)):
            try:
                x = float(cell)
            except ValueError:
                raise KitError("not a number", file=path, row=i, field=name, value=cell) from None
            if not math.isfinite(x):
                raise KitError("not finite", file=path, row=i, field=name, value=cell)
            dest.append(x)
    try:
        return PointsCurve(tuple(p), tuple(v))
    except KitError as exc:
        raise KitError(exc.message, file=path, field=exc.field, value=exc.value) from None
