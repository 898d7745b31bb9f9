"""The paper's membrane calibration: injected volumes against laser deflections.

Holds: the calibration file reader (format below), the fit of the ``w -> V``
table's correction, its residuals, and the verdict whether the membrane
(cartridge) needs replacing.

Never: edits the firmware table itself (it returns the gain; the constant
generator owns the table), or accepts a file it cannot fully validate.

File format (CSV, UTF-8)::

    # membrane: cartridge-07          <- optional comment lines, '#' first;
    # date: 2026-12-14                   'key: value' comments are kept as metadata
    v_injected_mL,w_mm                <- header, exactly these two columns (any order)
    0.0,-31.20
    20.0,-25.93
    ...

``v_injected_mL`` is the volume injected into the hydraulic side since the
start of the calibration (the start's absolute volume need not be known),
``w_mm`` the laser's centre-deflection reading (positive into the air chamber).
At least 3 rows; blank lines are ignored; every value a finite number; no
repeated volume; the deflection must rise strictly with the injected volume.

Fit (CHOICE), least squares, default ``gain``:
``v_injected = (1 + gain) * V_model(w) + offset``.
``V_model`` is the two-term model's volume coordinate (``ref.membrane``); the
``offset`` only absorbs the unknown volume at the start of the injection, and
``gain`` is the table's correction: the membrane's deformed shape is fuller
(gain > 0) or flatter than the model's, which scales every table entry, so
the corrected table is ``(1 + gain) * V_model(w)``. A shape change that no
single gain describes shows up in the residuals.
Alternative ``shape`` (needs >= 4 points): ``V_model = V_lin + V_nl`` splits into
its linear part (``pi a^2 w / 3``: the profile's fullness) and its radial-
displacement part (``w^3, w^5``); each gets its own gain,
``v = (1 + gain) V_lin + (1 + gain_nl) V_nl + offset``. An exact Foppl-Hencky
membrane is fitted by it to 0.4 mL rms over -45..40 mm, against 11 mL for the
single gain (the two-term ``u`` is what the model gets most wrong).

Verdict (CHOICE, see docs/calibration.md): replace the membrane when
  * the rms residual exceeds ``RMS_LIMIT_mL`` = 0.5 mL or the largest exceeds
    ``MAX_LIMIT_mL`` = 1.0 mL: the laser's +-60 um accuracy alone explains only
    ``dV/dw * 0.06 mm`` ~ 0.23 mL at the flat membrane (0.25 mL at 50 mm), so a
    larger miss after correction is the membrane's shape, and the paper's
    submillilitre claim no longer holds; or
  * ``|gain - baseline_gain|`` exceeds ``GAIN_LIMIT`` = 0.05: the cartridge has
    crept or lost prestretch since its reference calibration (``baseline_gain``,
    0 = the model itself); 5 % of the 50-300 mL region is 2.5-15 mL of table
    error, larger than the 3 % compliance accuracy the staircase asks for
    would tolerate if the correction were left stale.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ref.bench_params import BENCH, Membrane
from ref.errors import KitError
from ref.user_values import short_value

COLUMNS = ("v_injected_mL", "w_mm")
MIN_POINTS = 3
FIT_KINDS = ("gain", "shape")
RMS_LIMIT_mL = 0.5
MAX_LIMIT_mL = 1.0
GAIN_LIMIT = 0.05
LASER_ACCURACY_mm = 0.060  # the laser's stated accuracy (the paper: +-60 um)
# CHOICE: |v_injected_mL| <= 10 L, twenty times the membrane's whole swept volume (about 480 mL
# over its +-60 mm model range): no real injection comes near it, and it keeps the least squares
# finite (volumes of 1e308 overflowed to gain, offset and residuals of +-inf).
V_INJECTED_MAX_mL = 10_000.0


@dataclass(frozen=True)
class CalibrationData:
    path: str
    v_injected_mL: np.ndarray
    w_mm: np.ndarray
    rows: np.ndarray  # file line number of each point (1-based)
    metadata: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class CalibrationFit:
    fit: str  # "gain" or "shape"
    gain: float  # correction of the model's volume (of its linear part for "shape")
    gain_nl: float  # correction of the nonlinear (radial-displacement) part; = gain for "gain"
    offset_mL: float
    gain_std: float
    gain_nl_std: float
    residual_mL: np.ndarray  # measured - fitted
    rms_mL: float
    max_abs_mL: float
    baseline_gain: float
    n_points: int
    reasons: tuple[str, ...]

    @property
    def replace_membrane(self) -> bool:
        return bool(self.reasons)

    @property
    def verdict(self) -> str:
        return "replace membrane: " + "; ".join(self.reasons) if self.reasons else "membrane OK"

    def corrected_volume_coordinate_mL(self, w_mm: np.ndarray, membrane: Membrane = BENCH.membrane) -> np.ndarray:
        """The corrected ``w -> V`` relation (the table to load): ``(1 + gain) * V_model(w)``,
        or ``(1 + gain) V_lin + (1 + gain_nl) V_nl`` for the "shape" fit (0 at -50.8 mm still)."""
        v_lin, v_nl = model_parts_mL(w_mm, membrane)
        return (1.0 + self.gain) * v_lin + (1.0 + self.gain_nl) * v_nl

    def as_dict(self) -> dict:
        return {"fit": self.fit, "gain": self.gain, "gain_std": self.gain_std, "gain_nl": self.gain_nl,
                "gain_nl_std": self.gain_nl_std, "offset_mL": self.offset_mL,
                "rms_residual_mL": self.rms_mL, "max_abs_residual_mL": self.max_abs_mL,
                "n_points": self.n_points, "baseline_gain": self.baseline_gain,
                "replace_membrane": self.replace_membrane, "verdict": self.verdict,
                "limits": {"rms_mL": RMS_LIMIT_mL, "max_mL": MAX_LIMIT_mL, "gain": GAIN_LIMIT}}


def _number(text: str, path: Path, line: int, col: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise KitError("not a number", file=path, row=line, field=col, value=short_value(text)) from None
    if not math.isfinite(x):
        raise KitError("not a finite number", file=path, row=line, field=col, value=short_value(text))
    return x


def read_calibration(path: str | Path) -> CalibrationData:
    """Read and validate a calibration file (format in the module docstring)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # tolerate a spreadsheet BOM
    except FileNotFoundError:
        raise KitError("calibration file not found", file=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise KitError(f"cannot read calibration file ({exc})", file=path) from None
    meta: dict[str, str] = {}
    header: list[str] | None = None
    idx: dict[str, int] = {}
    vs, ws, rows = [], [], []
    for line_no, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            body = s[1:].strip()
            if ":" in body:
                k, v = body.split(":", 1)
                meta[k.strip()] = v.strip()
            continue
        cells = [c.strip() for c in next(csv.reader([s]))]
        if header is None:
            header = cells
            for col in header:
                if header.count(col) > 1:
                    raise KitError("duplicate column", file=path, row=line_no, field=col)
            for col in COLUMNS:
                if col not in header:
                    raise KitError(f"missing column (header must name {', '.join(COLUMNS)})",
                                   file=path, row=line_no, field=col, value=",".join(header))
            extra = [c for c in header if c not in COLUMNS]
            if extra:
                raise KitError(f"unknown column (allowed: {', '.join(COLUMNS)})", file=path, row=line_no,
                               field=extra[0])
            idx = {c: header.index(c) for c in COLUMNS}
            continue
        if len(cells) != len(header):
            raise KitError(f"expected {len(header)} fields, got {len(cells)}", file=path, row=line_no,
                           value=s)
        v_mL = _number(cells[idx["v_injected_mL"]], path, line_no, "v_injected_mL")
        if abs(v_mL) > V_INJECTED_MAX_mL:
            raise KitError(f"injected volume out of range (|v| <= {V_INJECTED_MAX_mL:g} mL)", file=path,
                           row=line_no, field="v_injected_mL", value=short_value(cells[idx["v_injected_mL"]]))
        vs.append(v_mL)
        ws.append(_number(cells[idx["w_mm"]], path, line_no, "w_mm"))
        rows.append(line_no)
    if header is None:
        raise KitError("empty calibration file (no header, no data)", file=path)
    if len(vs) < MIN_POINTS:
        raise KitError(f"needs at least {MIN_POINTS} data rows, got {len(vs)}", file=path, field="v_injected_mL")
    v, w, r = np.array(vs), np.array(ws), np.array(rows)
    order = np.argsort(v, kind="stable")
    v, w, r = v[order], w[order], r[order]
    dup = np.nonzero(np.diff(v) == 0)[0]
    if dup.size:
        i = int(dup[0]) + 1
        raise KitError(f"repeated injected volume (also on line {r[i - 1]})", file=path, row=int(r[i]),
                       field="v_injected_mL", value=float(v[i]))
    bad = np.nonzero(np.diff(w) <= 0)[0]
    if bad.size:
        i = int(bad[0]) + 1
        raise KitError(f"deflection does not rise with injected volume (line {r[i - 1]} has "
                       f"v={v[i - 1]:g} mL, w={w[i - 1]:g} mm)", file=path, row=int(r[i]), field="w_mm",
                       value=float(w[i]))
    return CalibrationData(path=str(path), v_injected_mL=v, w_mm=w, rows=r, metadata=meta)


def model_parts_mL(w_mm: np.ndarray, membrane: Membrane = BENCH.membrane) -> tuple[np.ndarray, np.ndarray]:
    """The model's volume coordinate split into its linear part (the profile's fullness,
    ``u``-free) and its nonlinear part (the radial displacement's ``w^3, w^5`` terms):
    ``V_model = V_lin + V_nl``, each 0 at ``w_zero_volume_mm``."""
    from ref.membrane import volume_poly_coeffs

    c = volume_poly_coeffs(membrane)
    w = np.asarray(w_mm, float)
    wz = membrane.w_zero_volume_mm
    v_lin = c[1] * (w - wz)
    v_nl = c[3] * (w**3 - wz**3) + c[5] * (w**5 - wz**5)
    return v_lin, v_nl


def fit_calibration(data: CalibrationData, membrane: Membrane = BENCH.membrane,
                    baseline_gain: float = 0.0, fit: str = "gain") -> CalibrationFit:
    """Least-squares correction of the model's ``w -> V`` and the verdict.

    ``fit="gain"``: ``v = (1 + gain) V_model(w) + offset`` (needs >= 3 points).
    ``fit="shape"``: ``v = (1 + gain) V_lin(w) + (1 + gain_nl) V_nl(w) + offset`` (>= 4 points),
    a separate correction of the radial-displacement part, which the two-term model
    gets least right (see docs/calibration.md).
    """
    from ref.membrane import monotone_limit_mm

    if fit not in FIT_KINDS:
        raise KitError(f"unknown fit (choose {', '.join(FIT_KINDS)})", field="fit", value=fit)
    wlim = monotone_limit_mm(membrane)
    out = np.nonzero(np.abs(data.w_mm) > wlim)[0]
    if out.size:
        i = int(out[0])
        raise KitError(f"deflection beyond the membrane model's range +-{wlim:.1f} mm", file=data.path,
                       row=int(data.rows[i]), field="w_mm", value=float(data.w_mm[i]))
    n = len(data.w_mm)
    v_lin, v_nl = model_parts_mL(data.w_mm, membrane)
    if fit == "gain":
        A = np.column_stack([v_lin + v_nl, np.ones(n)])
    else:
        A = np.column_stack([v_lin, v_nl, np.ones(n)])
    n_par = A.shape[1]
    if n <= n_par:
        raise KitError(f"fit '{fit}' needs at least {n_par + 1} data rows, got {n}", file=data.path,
                       field="v_injected_mL")
    coef, *_ = np.linalg.lstsq(A, data.v_injected_mL, rcond=None)
    resid = data.v_injected_mL - A @ coef
    s2 = float(resid @ resid) / (n - n_par)
    try:
        cov = s2 * np.linalg.inv(A.T @ A)
    except np.linalg.LinAlgError:  # deflections a few ulp apart: every row of A the same
        cov = np.full((n_par, n_par), np.nan)
    gain = float(coef[0]) - 1.0
    gain_nl = gain if fit == "gain" else float(coef[1]) - 1.0
    std = np.sqrt(np.diag(cov))
    if not (np.all(np.isfinite(coef)) and np.all(np.isfinite(std)) and np.all(np.isfinite(resid))):
        # a non-finite gain or residual is no verdict (and --json would print Infinity, not JSON)
        raise KitError(f"the '{fit}' fit is not finite: the deflections "
                       f"{float(data.w_mm[0]):g}..{float(data.w_mm[-1]):g} mm do not determine it", file=data.path,
                       field="w_mm", value=[float(data.w_mm[0]), float(data.w_mm[-1])])
    rms = float(np.sqrt(np.mean(resid**2)))
    mx = float(np.max(np.abs(resid)))
    reasons = []
    if rms > RMS_LIMIT_mL:
        reasons.append(f"rms residual {rms:.2f} mL > {RMS_LIMIT_mL} mL")
    if mx > MAX_LIMIT_mL:
        reasons.append(f"max residual {mx:.2f} mL > {MAX_LIMIT_mL} mL")
    if reasons and fit == "gain" and n >= 4:
        try:
            alt: CalibrationFit | None = fit_calibration(data, membrane, baseline_gain, fit="shape")
        except KitError:  # the hint's fit not determined: the "gain" verdict stands without it
            alt = None
        if alt is not None and alt.rms_mL <= RMS_LIMIT_mL and alt.max_abs_mL <= MAX_LIMIT_mL:
            reasons[-1] += " (the 'shape' fit meets the limits: the profile differs from the model's, try it)"
    if abs(gain - baseline_gain) > GAIN_LIMIT:
        reasons.append(f"gain {100 * gain:+.1f} % differs from baseline {100 * baseline_gain:+.1f} % "
                       f"by more than {100 * GAIN_LIMIT:.0f} %")
    return CalibrationFit(fit=fit, gain=gain, gain_nl=gain_nl, offset_mL=float(coef[-1]),
                          gain_std=float(std[0]), gain_nl_std=float(std[0] if fit == "gain" else std[1]),
                          residual_mL=resid, rms_mL=rms, max_abs_mL=mx, baseline_gain=float(baseline_gain),
                          n_points=n, reasons=tuple(reasons))


def synthetic_calibration(gain: float, offset_mL: float, w_mm: np.ndarray, noise_mm: float = 0.0,
                          seed: int = 0, membrane: Membrane = BENCH.membrane) -> tuple[np.ndarray, np.ndarray]:
    """``(v_injected_mL, w_read_mm)``: a membrane whose true ``V = (1+gain) V_model(w) + offset``,
    read by a laser with Gaussian error ``noise_mm`` (for tests and the bundled example)."""
    from ref.membrane import volume_coordinate_mL

    w = np.asarray(w_mm, float)
    v = (1.0 + gain) * volume_coordinate_mL(w, membrane) + offset_mL
    rng = np.random.default_rng(seed)
    return v, w + noise_mm * rng.standard_normal(w.shape)


EXAMPLE_GAIN = 0.025  # the bundled example's planted shape error (+2.5 %)
EXAMPLE_START_mL = 30.0  # volume coordinate when the injection starts
EXAMPLE_NOISE_mm = 0.020  # bench.md's deflection noise, rms
EXAMPLE_SEED = 7


def example_calibration_csv(membrane: Membrane = BENCH.membrane) -> str:
    """The text of ``ref/data/membrane_calibration_example.csv``: 0-260 mL injected in 20 mL
    steps into a membrane planted with ``EXAMPLE_GAIN``, read with ``EXAMPLE_NOISE_mm`` laser noise."""
    from ref.membrane import deflection_from_volume_mm

    v_inj = np.arange(0.0, 261.0, 20.0)
    # true volume coordinate (1+g) V_model(w) = start + injected  ->  w
    w_true = deflection_from_volume_mm((EXAMPLE_START_mL + v_inj) / (1.0 + EXAMPLE_GAIN), membrane)
    rng = np.random.default_rng(EXAMPLE_SEED)
    w_read = w_true + EXAMPLE_NOISE_mm * rng.standard_normal(w_true.shape)
    lines = ["# membrane: example-cartridge (synthetic)",
             "# source: generated by ref.membrane_calibration.example_calibration_csv from the two-term model",
             f"# planted: gain {EXAMPLE_GAIN:+.3f}, injection starting at V = {EXAMPLE_START_mL:g} mL, "
             f"laser noise {EXAMPLE_NOISE_mm:g} mm rms (seed {EXAMPLE_SEED})",
             "v_injected_mL,w_mm"]
    lines += [f"{v:.1f},{w:.3f}" for v, w in zip(v_inj, w_read)]
    return "\n".join(lines) + "\n"


def example_path() -> Path:
    return Path(__file__).with_name("data") / "membrane_calibration_example.csv"
