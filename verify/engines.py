"""`compliance golden run --engine firmware|model|float --stimulus S --out R`: one stimulus, one engine.

- ``firmware``: the host C harness (``golden.build.run_harness``) -> a vector file
  (``golden.vectors`` format, lzma).
- ``model``: the numba integer model (``ref.int_model``) from a fresh state -> a
  vector file in the same format (byte-comparable with the firmware's).
- ``float``: the float reference controller (``ref.float_controller``) fed each
  ADC code's bin-midpoint voltage -> a ``.npz`` file (format below).

Host bytes in the float engine: the float controller has no byte protocol, so
the stimulus's frames are interpreted by the integer model's protocol layer
(the firmware's own rules: CRC, range checks, NAKs, staging) and the settings
that result -- enable, an accepted SET_INTEGRATOR, and the curve that becomes
active at the tick where the firmware swaps it in (linear: slope_q4_12/4096,
intercept_q9_6/64; loaded table: its entries at their bin-midpoint pressures)
-- are applied to the float controller before the same tick.

Float result (``.npz``, written atomically; ``numpy.load``): float64 columns,
one value per tick, named like the vector fields but in physical units --
``dac`` (the command in DAC codes, u_mV * 4096/5000, NOT rounded or clamped to
integers), ``integ`` (integrator, DAC codes), ``v_mL``, ``v_set_mL``, ``e_mL``,
``p_fluid_mmHg``, ``p_air_mmHg``, ``u_mV``, ``mode`` (0 disabled, 1 PI, 2 vent),
plus int64 ``slope_q4_12`` / ``curve_kind`` (the curve in effect), and ``meta``
(a JSON string: format ``compliance-float-result/1``, engine, stimulus, n_ticks).

Never: compares results (``verify.result_diff`` does), or writes non-atomically.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import zipfile
import zlib
from pathlib import Path

import numpy as np
from numba import njit

from ref.errors import KitError

FLOAT_FORMAT = "compliance-float-result/1"
FLOAT_COLUMNS = ("dac", "integ", "v_mL", "v_set_mL", "e_mL", "p_fluid_mmHg", "p_air_mmHg", "u_mV", "mode")

# trace columns
TR_ENABLED, TR_SET_INTEG, TR_INTEG, TR_SWAPPED, TR_KIND, TR_SLOPE, TR_ICPT, TR_TABLE = range(8)


@njit(cache=True)
def _protocol_trace(st, k, dbg, adc, host, offs, trace, tables):
    """Run the integer model; per tick record the host settings the float engine must mirror."""
    n_tab = 0
    for i in range(adc.shape[0]):
        before = st[_S_INTEG]
        for b in range(offs[i], offs[i + 1]):
            _rx(st, k, dbg, np.int64(host[b]))
        trace[i, TR_ENABLED] = st[_S_ENABLED]
        trace[i, TR_SET_INTEG] = 1 if st[_S_INTEG] != before else 0
        trace[i, TR_INTEG] = st[_S_INTEG]
        _tick(st, k, dbg, np.int64(adc[i, 0]), np.int64(adc[i, 1]), np.int64(adc[i, 2]))
        st[_S_TX_COUNT] = 0
        trace[i, TR_SWAPPED] = 1 if (st[_S_FLAGS] & k[_K_FLAG_SWAPPED]) != 0 else 0
        trace[i, TR_KIND] = st[_S_CURVE_KIND]
        trace[i, TR_SLOPE] = st[_S_SLOPE]
        trace[i, TR_ICPT] = st[_S_INTERCEPT]
        trace[i, TR_TABLE] = -1
        if trace[i, TR_SWAPPED] == 1 and st[_S_CURVE_KIND] == k[_K_CURVE_TABLE] and n_tab < tables.shape[0]:
            off = k[_K_OFF_SP0] if st[_S_SP_ACTIVE] == 0 else k[_K_OFF_SP1]
            for j in range(tables.shape[1]):
                tables[n_tab, j] = st[off + j]
            trace[i, TR_TABLE] = n_tab
            n_tab += 1
    return n_tab


from ref import int_model as _M  # noqa: E402

_rx, _tick = _M.ck_rx_byte, _M.ck_tick
_S_INTEG, _S_ENABLED, _S_TX_COUNT, _S_FLAGS = _M.S_INTEG, _M.S_ENABLED, _M.S_TX_COUNT, _M.S_FLAGS
_S_CURVE_KIND, _S_SLOPE, _S_INTERCEPT, _S_SP_ACTIVE = _M.S_CURVE_KIND, _M.S_SLOPE, _M.S_INTERCEPT, _M.S_SP_ACTIVE
_K_FLAG_SWAPPED, _K_CURVE_TABLE = _M.K_FLAG_CURVE_SWAPPED, _M.K_CURVE_TABLE
_K_OFF_SP0, _K_OFF_SP1 = _M.K_OFF_SP0, _M.K_OFF_SP1


from ref import float_controller as _fc  # noqa: E402


@njit(cache=True)
def _float_loop(ist, f, tables, volts, trace, slope_div, icpt_div, codes_per_mV, p_lo, p_hi,
                cmd_enable, cmd_linear, cmd_table, cmd_integ, out):
    prev_enabled = -1
    for i in range(volts.shape[0]):
        if trace[i, 0] != prev_enabled:
            _fc.event(ist, f, tables, cmd_enable, float(trace[i, 0]), 0.0, 0.0)
            prev_enabled = trace[i, 0]
        if trace[i, 1] == 1:
            _fc.event(ist, f, tables, cmd_integ, trace[i, 2] / 524288.0 / codes_per_mV, 0.0, 0.0)
        if trace[i, 3] == 1:
            if trace[i, 7] >= 0:
                _fc.event(ist, f, tables, cmd_table, float(trace[i, 7]), p_lo, p_hi)
            else:
                _fc.event(ist, f, tables, cmd_linear, trace[i, 5] / slope_div, trace[i, 6] / icpt_div, 0.0)
        _fc.tick(ist, f, tables, 0, 0, 0, volts[i, 0], volts[i, 1], volts[i, 2])
        out[i, 0] = f[6] * codes_per_mV
        out[i, 1] = f[0] * codes_per_mV
        out[i, 2] = f[3]
        out[i, 3] = f[4]
        out[i, 4] = f[5]
        out[i, 5] = f[1]
        out[i, 6] = f[2]
        out[i, 7] = f[6]
        out[i, 8] = f[7]


def run_float(stim) -> dict[str, np.ndarray]:
    """The float reference on a stimulus (see the module docstring); columns as FLOAT_COLUMNS."""
    from ref import float_controller as fc
    from ref import host_commands as hc
    from ref.bench_params import BENCH
    from ref.datapath_constants import DEFAULT_FORMAT, adc_code_midpoint_to_phys, build_constants
    from ref.int_model import new_debug
    from ref.int_model_bounds import code_midpoint_volts
    from verify.model_runtime import new_model

    c = build_constants().as_dict()
    m = new_model()
    n = stim.n_ticks
    adc = np.asarray(stim.adc, dtype=np.int64)
    trace = np.zeros((n, 8), dtype=np.int64)
    tables_q = np.zeros((max(1, n // 100 + 8), c["CK_SP_TABLE_LEN"]), dtype=np.int64)
    n_tab = _protocol_trace(m.st, m.k, new_debug(), adc, np.frombuffer(stim.host, np.uint8),
                            np.asarray(stim.host_offsets, np.int64), trace, tables_q)
    lsb = 1.0 / (1 << DEFAULT_FORMAT.v_frac_bits)
    tables = np.ascontiguousarray(tables_q[:max(1, n_tab)] * lsb, dtype=np.float64)
    ch = BENCH.converters.fluid
    p_lo = float(adc_code_midpoint_to_phys(0, ch))
    p_hi = float(adc_code_midpoint_to_phys(1 << DEFAULT_FORMAT.adc_bits, ch))
    # the power-up curve of the firmware (CK_DEFAULT_*), disabled as CK_ENABLED_AT_INIT
    ist, f = fc.new_state(enabled=bool(c["CK_ENABLED_AT_INIT"]),
                          slope_mL_per_mmHg=c["CK_DEFAULT_SLOPE_Q4_12"] / (1 << DEFAULT_FORMAT.slope_frac_bits),
                          intercept_mL=c["CK_DEFAULT_INTERCEPT_Q9_6"] * lsb)
    volts = code_midpoint_volts(np.minimum(adc, DEFAULT_FORMAT.adc_max))
    out = np.empty((n, len(FLOAT_COLUMNS)))
    cpm = BENCH.converters.dac_codes / BENCH.converters.dac_full_scale_mV
    _float_loop(ist, f, tables, volts, trace, float(1 << DEFAULT_FORMAT.slope_frac_bits),
                float(1 << DEFAULT_FORMAT.v_frac_bits), cpm, p_lo, p_hi, hc.CMD_ENABLE, hc.CMD_SET_LINEAR,
                hc.CMD_SET_TABLE, hc.CMD_SET_INTEGRATOR, out)
    cols = {name: out[:, i].copy() for i, name in enumerate(FLOAT_COLUMNS)}
    cols["slope_q4_12"] = trace[:, TR_SLOPE].copy()
    cols["curve_kind"] = trace[:, TR_KIND].copy()
    return cols


def write_float_result(path: str | Path, cols: dict[str, np.ndarray], meta: dict) -> Path:
    from ref.atomic import atomic_path

    meta = {"format": FLOAT_FORMAT, **meta}
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, meta=np.array(json.dumps(meta)), **cols)
    return Path(path)


# Per-tick int64 columns beside FLOAT_COLUMNS (the curve in effect; read by verify.result_diff).
CURVE_COLUMNS = ("slope_q4_12", "curve_kind")


def read_float_result(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """Columns and meta of a float result; KitError naming the file and the field on bad input,
    checked here once so that the users (verify.result_diff) can index the columns freely."""
    from ref.user_values import parse_json_text, short_value
    from golden.vectors import check_result_meta

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            cols = {k: z[k] for k in z.files if k != "meta"}
            meta_text = str(z["meta"]) if "meta" in z.files else "{}"
    # a damaged zip fails in zipfile, zlib or numpy's header parser, as any of these
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise KitError(f"not a float result file ({exc})", file=path) from exc
    meta = parse_json_text(meta_text, path, "metadata ", field="meta")
    if not isinstance(meta, dict):
        raise KitError("not a float result (meta must be a JSON object)", file=path, field="meta",
                       value=short_value(meta))
    if meta.get("format") != FLOAT_FORMAT:
        raise KitError(f"not a float result (format must be {FLOAT_FORMAT!r})", file=path, field="meta.format",
                       value=short_value(meta.get("format")))
    check_result_meta(meta, path)
    missing = [c for c in (*FLOAT_COLUMNS, *CURVE_COLUMNS) if c not in cols]
    if missing:
        raise KitError("not a float result (missing columns)", file=path, field=",".join(missing))
    names = (*FLOAT_COLUMNS, *CURVE_COLUMNS)
    for name in names:
        a = cols[name]
        # a non-.npy member loads as bytes; text or bool would fail (or compare wrongly) in the diff
        if not isinstance(a, np.ndarray) or a.dtype.kind not in "iuf" or a.ndim != 1:
            raise KitError("not a float result (column must be a 1-D numeric array)", file=path, field=name,
                           value=short_value(a.dtype.str if isinstance(a, np.ndarray) else type(a).__name__))
    lengths = [len(cols[name]) for name in names]
    n = max(set(lengths), key=lengths.count)  # the length most columns share: the odd one out is named
    for name, length in zip(names, lengths):
        if length != n:
            raise KitError(f"not a float result ({length} ticks where the other columns have {n})", file=path,
                           field=name, value=length)
    for name in names:
        a = cols[name]
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:  # NaN compares false with every bound: the diff would pass it silently
            raise KitError(f"not a float result (non-finite value at tick {int(bad[0])})", file=path, field=name,
                           value=float(a[bad[0]]))
    return cols, meta


def run_engine(args: argparse.Namespace) -> int:
    from golden.stimulus import read_stimulus
    from ref.atomic import check_out_file

    stim_path, out = Path(args.stimulus), check_out_file(args.out)  # before the run, not after it
    stim = read_stimulus(stim_path)  # KitError on a bad file
    digest = hashlib.sha256(stim_path.read_bytes()).hexdigest()
    meta = {"engine": args.engine, "stimulus": str(stim_path), "stimulus_sha256": digest, "n_ticks": stim.n_ticks}
    if args.engine == "firmware":
        from golden.build import run_harness

        run_harness(stim_path, out, meta=meta)
    elif args.engine == "model":
        from golden.vectors import write_vectors
        from verify.model_runtime import run_model_raw

        write_vectors(out, stim.n_ticks, run_model_raw(stim), meta)
    elif args.engine == "float":
        write_float_result(out, run_float(stim), meta)
    else:
        raise KitError("unknown engine", field="--engine", value=args.engine)
    print(f"{args.engine}: {stim.n_ticks} ticks -> {out}")
    return 0
