"""`compliance golden diff A B`: compare two result files of `compliance golden run`.

- integer vs integer (vector files of the firmware or the model): every field of
  every tick and the reply bytes must be equal; a mismatch prints the first
  differing tick and field, expected (A) and got (B), and both results (and the
  stimulus inputs, when the file's metadata names a readable stimulus) for the
  ticks before it; exit 1.
- float vs integer (either order): each tick is compared against the derived
  bound of docs/model_float_bound.md (``ref.int_model_bounds``) -- pressures,
  v, v_set (bound of the curve in effect), e, and, while neither side clamps or
  holds its integrator (nor the firmware reports a sensor fault: the float
  reference has no supervision), the integrator (previous difference + one increment
  bound) and the DAC code (bound given the integrator difference brought in);
  the first tick outside its bound is reported like a mismatch. The output says
  that bounds, not equality, were checked.
- float vs float: equal within 1e-9 relative, else the first difference.

Never: runs an engine, or writes anything.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ref.errors import KitError

CONTEXT_TICKS = 5


def _kind(path: Path) -> str:
    try:
        head = path.read_bytes()[:6]
    except OSError as exc:
        raise KitError(f"cannot read ({exc.strerror})", file=path) from exc
    if head == b"CKVECT":
        return "int"
    if head[:2] == b"PK":
        return "float"
    raise KitError("neither a vector file (CKVECT) nor a float result (.npz)", file=path, value=head)


def _stimulus_rows(meta: dict, a: int, b: int) -> list[dict] | None:
    p = meta.get("stimulus")
    if not p or not Path(p).exists():
        return None
    from golden.stimulus import read_stimulus

    s = read_stimulus(p)
    return [{"tick": t, "adc": s.adc[t].tolist(), "host": s.host_bytes(t).hex(" ") or "-"} for t in range(a, b + 1)]


def _same_stimulus(ma: dict, mb: dict, a: Path, b: Path) -> None:
    sa, sb = ma.get("stimulus_sha256"), mb.get("stimulus_sha256")
    if sa and sb and sa != sb:
        raise KitError(f"results of different stimuli ({ma.get('stimulus')} vs {mb.get('stimulus')})", file=b,
                       field="meta.stimulus_sha256", value=sb[:12])


def _diff_int(a: Path, b: Path, out) -> int:
    from golden.vectors import read_vectors
    from verify.vector_compare import first_mismatch, format_context, tick_row

    va, vb = read_vectors(a), read_vectors(b)
    _same_stimulus(va.meta, vb.meta, a, b)
    mm = first_mismatch(va, vb)
    if mm is None:
        print(f"equal: {a} and {b}: {va.n_ticks} ticks, every field of every tick", file=out)
        return 0
    print(f"DIFFER: {a} (expected) vs {b} (got): {mm.describe()}", file=out)
    t = min(mm.tick, va.n_ticks - 1, vb.n_ticks - 1)
    lo = max(0, t - CONTEXT_TICKS)
    inp = _stimulus_rows(va.meta, lo, t) or _stimulus_rows(vb.meta, lo, t)
    if inp:
        print("inputs:\n" + format_context(inp), file=out)
    print(f"{a}:\n" + format_context([{"tick": i, **tick_row(va, i)} for i in range(lo, t + 1)]), file=out)
    print(f"{b}:\n" + format_context([{"tick": i, **tick_row(vb, i)} for i in range(lo, t + 1)]), file=out)
    return 1


def float_vs_int_excess(fl: dict[str, np.ndarray], vi) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]:
    """Per tick and output: |int - float| and its bound, and the mask of ticks where the PI
    bounds apply (both PI, neither clamped or held, this tick and the one before)."""
    from ref.datapath_constants import build_constants
    from ref.int_model_bounds import float_bounds

    B = float_bounds()
    c = build_constants().as_dict()
    lsb = B.v_lsb_mL
    n = min(len(fl["dac"]), vi.n_ticks)
    g = {k: np.asarray(vi[k][:n], dtype=np.float64) for k in ("dac", "integ_q12_19", "v_q9_6", "v_set_q9_6",
                                                               "e_q9_6", "p_fluid_q9_6", "p_air_q9_6")}
    flags = np.asarray(vi["flags"][:n], dtype=np.int64)
    kind = fl["curve_kind"][:n]
    slope = fl["slope_q4_12"][:n]
    d = {"p_fluid": np.abs(g["p_fluid_q9_6"] * lsb - fl["p_fluid_mmHg"][:n]),
         "p_air": np.abs(g["p_air_q9_6"] * lsb - fl["p_air_mmHg"][:n]),
         "v": np.abs(g["v_q9_6"] * lsb - fl["v_mL"][:n]),
         "v_set": np.abs(g["v_set_q9_6"] * lsb - fl["v_set_mL"][:n]),
         "e": np.abs(g["e_q9_6"] * lsb - fl["e_mL"][:n])}
    v_b = np.full(n, B.v_mL)
    vs_b = np.where(kind == 0, B.v_set_mL(slope), B.v_set_mL(0, table=True))
    bnd = {"p_fluid": np.full(n, B.p_mmHg), "p_air": np.full(n, B.p_mmHg), "v": v_b, "v_set": vs_b,
           "e": vs_b + v_b}
    i_int = g["integ_q12_19"] / 2**19
    i_fl = fl["integ"][:n]
    di = np.abs(i_int - i_fl)
    lim = c["CK_INTEG_MAX_Q12_19"] / 2**19
    from golden.protocol import FLAG_ENABLED, FLAG_OVERPRESSURE, FLAG_SENSOR_FAULT

    # the float reference has no sensor supervision: a faulted tick holds only the firmware
    pi = (fl["mode"][:n] == 1) & ((flags & FLAG_ENABLED) != 0) & ((flags & (FLAG_OVERPRESSURE | FLAG_SENSOR_FAULT)) == 0)
    free = pi & ((flags & 0x3C) == 0) & (np.abs(i_int) < lim) & (np.abs(i_fl) < lim - 1e-9) & \
        (fl["dac"][:n] > 0) & (fl["dac"][:n] < c["CK_DAC_MAX"])
    ok = free & np.r_[False, free[:-1]] & ((flags & 0x40) == 0)
    e_abs = np.abs(fl["e_mL"][:n])
    inc_b = B.inc_codes(bnd["e"], e_abs)
    prev_di = np.r_[0.0, di[:-1]]
    d["integ"] = np.where(ok, di, 0.0)
    bnd["integ"] = np.where(ok, prev_di + inc_b, np.inf)
    d["dac"] = np.where(ok, np.abs(g["dac"] - fl["dac"][:n]), 0.0)
    bnd["dac"] = np.where(ok, B.dac_codes(bnd["e"], e_abs, prev_di), np.inf)
    return d, bnd, ok


def _diff_float_int(fpath: Path, ipath: Path, out) -> int:
    from golden.vectors import read_vectors
    from verify.engines import read_float_result

    fl, fmeta = read_float_result(fpath)
    vi = read_vectors(ipath)
    _same_stimulus(fmeta, vi.meta, fpath, ipath)
    if len(fl["dac"]) != vi.n_ticks:
        raise KitError(f"{len(fl['dac'])} float ticks vs {vi.n_ticks} integer ticks", file=fpath, field="n_ticks")
    if vi.n_ticks == 0:  # the bound summary below takes maxima over the ticks
        raise KitError("no ticks to compare", file=fpath, field="n_ticks", value=0)
    d, bnd, ok = float_vs_int_excess(fl, vi)
    print(f"float {fpath} vs integer {ipath}: compared against the derived float bounds "
          f"(docs/model_float_bound.md), not for equality; PI bounds on {int(ok.sum())} of {vi.n_ticks} ticks "
          f"(both unsaturated, no clamp, hold, vent or curve swap)", file=out)
    first = None
    for name in d:
        bad = np.flatnonzero(d[name] > bnd[name] * (1 + 1e-12) + 1e-12)
        fin = np.isfinite(bnd[name])
        worst = float((d[name][fin] / np.maximum(bnd[name][fin], 1e-300)).max()) if fin.any() else 0.0
        print(f"  {name:8s} max |diff| {float(d[name].max()):.6g}  max bound {float(bnd[name][fin].max()) if fin.any() else 0:.6g}"
              f"  worst diff/bound {worst:.3f}  outside bound: {bad.size} ticks", file=out)
        if bad.size and (first is None or bad[0] < first[0]):
            first = (int(bad[0]), name)
    if first is None:
        print("within bounds on every tick", file=out)
        return 0
    t, name = first
    print(f"OUTSIDE BOUND at tick {t}, field '{name}': |diff| {d[name][t]:.6g} > bound {bnd[name][t]:.6g}", file=out)
    lo = max(0, t - CONTEXT_TICKS)
    from verify.vector_compare import format_context, tick_row

    rows = [{"tick": i, **{k: f"{fl[k][i]:.4f}" for k in ("dac", "integ", "v_mL", "v_set_mL", "e_mL")},
             "int dac": int(vi["dac"][i]), "int integ": f"{vi['integ_q12_19'][i] / 2**19:.4f}"}
            for i in range(lo, t + 1)]
    print(format_context(rows), file=out)
    inp = _stimulus_rows(fmeta, lo, t) or _stimulus_rows(vi.meta, lo, t)
    if inp:
        print("inputs:\n" + format_context(inp), file=out)
    del tick_row
    return 1


def _diff_float_float(a: Path, b: Path, out) -> int:
    from verify.engines import FLOAT_COLUMNS, read_float_result

    fa, _ = read_float_result(a)
    fb, _ = read_float_result(b)
    for name in FLOAT_COLUMNS:
        x, y = fa[name], fb[name]
        if x.shape != y.shape:
            print(f"DIFFER: '{name}' has {x.size} vs {y.size} ticks", file=out)
            return 1
        bad = np.flatnonzero(~np.isclose(x, y, rtol=1e-9, atol=1e-12))
        if bad.size:
            t = int(bad[0])
            print(f"DIFFER at tick {t}, field '{name}': {x[t]!r} vs {y[t]!r} ({bad.size} ticks)", file=out)
            return 1
    print(f"equal (float, rtol 1e-9): {a} and {b}", file=out)
    return 0


def diff_results(args: argparse.Namespace) -> int:
    a, b = Path(args.a), Path(args.b)
    ka, kb = _kind(a), _kind(b)
    out = sys.stdout
    if ka == kb == "int":
        return _diff_int(a, b, out)
    if ka == kb == "float":
        return _diff_float_float(a, b, out)
    return _diff_float_int(a, b, out) if ka == "float" else _diff_float_int(b, a, out)
