"""Recording files: the one reader and the one writer of ``shared/recording-format.md``.

Holds ``Recording`` (a validated run of the bench as the host DAQ logged it),
``read_recording`` for ``NAME.csv`` + ``NAME.json``, ``NAME.parquet`` and
``NAME.tdms``, and ``write_recording`` (validated, atomic). Every malformed
input -- a parser's own error included -- becomes a ``KitError`` naming the
file, the column or sidecar key, and the first bad row.

Never: model, resample or filter the data (that is the consumer's job), or
write an output path directly (``ref.atomic``).

Row numbers: CHOICE: data rows are counted from 1 (row 1 is the first sample,
i.e. line 2 of a CSV file under its header; a CSV message also names the
line). The same numbering holds for every format.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pandas as pd

from ref.atomic import atomic_path
from ref.errors import KitError
from ref.user_values import finite_float, parse_json_text, short_value

FORMAT_ID = "compliance-recording/1"

# column -> unit, in the spec's order.
REQUIRED_COLUMNS: dict[str, str] = {
    "t_s": "s",
    "p_fluid_mmHg": "mmHg",
    "p_air_mmHg": "mmHg",
    "w_mm": "mm",
    "q_in_Lmin": "L/min",
    "u_valve_mV": "mV",
    "slope_mL_per_mmHg": "mL/mmHg",
    "intercept_mL": "mL",
    "enabled": "0 or 1",
}
REQUIRED_SIDECAR_KEYS: tuple[str, ...] = ("format", "sample_rate_hz")
SUFFIXES: tuple[str, ...] = (".csv", ".parquet", ".tdms")
PARQUET_META_KEY = b"recording"
TDMS_GROUP = "data"
# CHOICE: TDMS properties hold only scalars; a sidecar value that is a list,
# null or an empty object is stored as JSON text under "KEY:json".
TDMS_JSON_SUFFIX = ":json"
# CHOICE: every integer in a sidecar fits int64: TDMS stores integer properties as Int64 at most
# (2**64 failed the conversion with struct.error), and 10**400 overflows a consumer's float().
SIDECAR_INT_RANGE = (-(1 << 63), (1 << 63) - 1)


@dataclass
class Recording:
    """One validated recording. ``data`` has every required column (float64;
    ``enabled`` int64) plus any extra columns as read; ``sidecar`` keeps unknown keys."""

    data: pd.DataFrame
    sidecar: dict
    path: Path | None = None

    @property
    def sample_rate_hz(self) -> float:
        return recording_sample_rate_hz(self)

    def __len__(self) -> int:
        return len(self.data)


def recording_sample_rate_hz(rec: Recording) -> float:
    """The sidecar's nominal logger rate (validated positive and finite on read)."""
    return float(rec.sidecar["sample_rate_hz"])


def measured_sample_rate_hz(rec: Recording) -> float:
    """Rate from the time column: (n - 1) / (t_last - t_first); nan for one sample."""
    t = rec.data["t_s"].to_numpy()
    return (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 else math.nan


# ---------------------------------------------------------------- validation

def validate_sidecar(sidecar: object, file: str | Path) -> dict:
    """Check a sidecar object; return it (unchanged) or raise KitError naming file and key."""
    if not isinstance(sidecar, dict):
        raise KitError(f"sidecar must be a JSON object, got {type(sidecar).__name__}", file=file)
    for key in REQUIRED_SIDECAR_KEYS:
        if key not in sidecar:
            raise KitError(f"sidecar is missing the required key '{key}'", file=file, field=key)
    if sidecar["format"] != FORMAT_ID:
        raise KitError(f"sidecar format must be '{FORMAT_ID}'", file=file, field="format", value=sidecar["format"])
    _check_sidecar_ints(sidecar, file)
    rate = sidecar["sample_rate_hz"]
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or finite_float(rate) is None or rate <= 0:
        raise KitError("sample rate must be a positive finite number (Hz)", file=file, field="sample_rate_hz",
                       value=short_value(rate))
    try:
        json.dumps(sidecar, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise KitError(f"sidecar is not representable as JSON: {exc}", file=file) from None
    return sidecar


def _check_sidecar_ints(sidecar: dict, file: str | Path) -> None:
    """KitError at the first integer outside SIDECAR_INT_RANGE, named by its key path (``pump.rate_bpm``)."""
    lo, hi = SIDECAR_INT_RANGE
    todo: list[tuple[str, object]] = [("", sidecar)]
    while todo:  # iterative: a sidecar may be nested as deeply as the JSON parser allows
        path, node = todo.pop()
        if isinstance(node, dict):
            todo.extend((f"{path}.{k}" if path else str(k), v) for k, v in reversed(node.items()))
        elif isinstance(node, list):
            todo.extend((f"{path}[{i}]", v) for i, v in reversed(list(enumerate(node))))
        elif isinstance(node, int) and not isinstance(node, bool) and not lo <= node <= hi:
            raise KitError("number out of range (a sidecar integer must fit int64)", file=file, field=path,
                           value=short_value(node))


def _first_true(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _numeric_column(col: pd.Series, name: str, file: str | Path) -> np.ndarray:
    """The column as float64, or KitError at its first non-numeric / non-finite row."""
    kind = col.dtype.kind
    if kind in "mMcSUV" or isinstance(col.dtype, pd.CategoricalDtype):
        raise KitError(f"non-numeric column of type {col.dtype}", file=file, field=name, row=1,
                       value=_py(col.iloc[0]))
    if kind == "b":  # True/False is not number syntax, for 'enabled' either (0 or 1)
        raise KitError("non-numeric (boolean) column", file=file, field=name, row=1, value=_py(col.iloc[0]))
    if kind in "iuf":
        vals = col.to_numpy(dtype=float, na_value=np.nan)
    else:  # object: per cell, so the first bad row can be named
        num = pd.Series([_cell_number(x) for x in col], index=col.index, dtype=float)
        bad = num.isna().to_numpy() & col.notna().to_numpy()
        if bad.any():
            k = _first_true(bad)
            raise KitError("non-numeric value", file=file, field=name, row=k + 1,
                           value=short_value(_py(col.iloc[k])))
        vals = num.to_numpy(dtype=float, na_value=np.nan)
    finite = np.isfinite(vals)
    if not finite.all():
        k = _first_true(~finite)
        raise KitError("non-finite or missing value", file=file, field=name, row=k + 1,
                       value=short_value(_py(col.iloc[k])))
    return vals


def _cell_number(x: object) -> float:
    """One object cell as a float (nan when it is not a number: lists, bools, text)."""
    if isinstance(x, (bool, np.bool_)) or x is None:
        return math.nan
    if isinstance(x, (int, float, np.integer, np.floating)):
        f = finite_float(x)  # pandas keeps a 400-digit CSV integer as a Python int: float() overflows
        return f if f is not None else (math.inf if x > 0 else -math.inf)
    if isinstance(x, (str, bytes)):
        try:
            return parse_number(x.decode("utf-8", "replace") if isinstance(x, bytes) else x)
        except ValueError:
            return math.nan
    return math.nan


def parse_number(text: str) -> float:
    """A decimal number as written in a CSV cell: Python's float syntax without its
    digit-group underscores ("1_000" is not a logger's number)."""
    if "_" in text:
        raise ValueError(text)
    return float(text)


def _py(x: object) -> object:
    return x.item() if isinstance(x, np.generic) else x


def validate_frame(df: pd.DataFrame, file: str | Path) -> pd.DataFrame:
    """Check the columns of the spec; return a new frame (required columns typed, extras kept)."""
    names = [str(c) for c in df.columns]
    dup = _first_duplicate(names)
    if dup is not None:
        raise KitError("duplicate column name", file=file, field=dup)
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    if missing:
        raise KitError(f"missing required column(s) {', '.join(missing)}", file=file, field=missing[0])
    if len(df) == 0:
        raise KitError("recording holds no data rows", file=file)
    out = df.copy()
    out.columns = names
    for name in REQUIRED_COLUMNS:
        out[name] = _numeric_column(df.iloc[:, names.index(name)], name, file)
    t = out["t_s"].to_numpy()
    step_bad = np.diff(t) <= 0
    if step_bad.any():
        k = _first_true(step_bad) + 1
        raise KitError(f"time not strictly increasing ({float(t[k])!r} s after {float(t[k - 1])!r} s)",
                       file=file, field="t_s", row=k + 1, value=float(t[k]))
    en = out["enabled"].to_numpy()
    bad_en = (en != 0.0) & (en != 1.0)
    if bad_en.any():
        k = _first_true(bad_en)
        raise KitError("enabled must be 0 or 1", file=file, field="enabled", row=k + 1, value=float(en[k]))
    out["enabled"] = en.astype(np.int64)
    return out.reset_index(drop=True)


def _first_duplicate(names: list[str]) -> str | None:
    seen: set[str] = set()
    for n in names:
        if n in seen:
            return n
        seen.add(n)
    return None


# ---------------------------------------------------------------- reading

def read_recording(path: str | Path) -> Recording:
    """Read and validate a recording by its suffix (.csv with .json sidecar, .parquet, .tdms)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".json":
        raise KitError("this is a sidecar; give the recording's .csv (or .parquet / .tdms)", file=path)
    if suffix not in SUFFIXES:
        raise KitError(f"unknown recording suffix '{path.suffix}' (expected {', '.join(SUFFIXES)})", file=path)
    if not path.is_file():
        raise KitError("recording file not found", file=path)
    reader = {".csv": _read_csv, ".parquet": _read_parquet, ".tdms": _read_tdms}[suffix]
    try:
        df, sidecar = reader(path)
    except OSError as exc:  # unreadable file or sidecar (permissions, a directory, I/O error)
        raise KitError(f"cannot read: {exc.strerror or exc}", file=exc.filename or path) from None
    return Recording(data=df, sidecar=sidecar, path=path)


def sidecar_path(csv_path: str | Path) -> Path:
    return Path(csv_path).with_suffix(".json")


def _parse_json_text(text: str, file: Path) -> object:
    return parse_json_text(text, file, what="sidecar ")


def _read_sidecar_file(path: Path) -> dict:
    if not path.is_file():
        raise KitError("sidecar file not found (a .csv recording needs NAME.json beside it)", file=path)
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise KitError(f"sidecar is not UTF-8 text (byte {exc.start})", file=path) from None
    if not text.strip():
        raise KitError("sidecar file is empty", file=path)
    return validate_sidecar(_parse_json_text(text, path), path)


def _decode_text(raw: bytes, path: Path) -> str:
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise KitError(f"not UTF-8 text (byte {exc.start})", file=path) from None
    if "\x00" in text:
        raise KitError(f"NUL byte at character {text.index(chr(0))}: not a CSV text file", file=path)
    return text


def _csv_header(text: str, path: Path) -> list[str]:
    try:  # the first CSV record, exactly as the strict pass will see it
        first = next(csv.reader(io.StringIO(text, newline="")), [])
    except csv.Error as exc:
        raise KitError(f"unreadable header line: {exc}", file=path) from None
    if not any(n.strip() for n in first):
        raise KitError("empty file (no header line)", file=path)
    names = [n.strip() for n in first]
    for i, n in enumerate(names):
        if not n:
            raise KitError(f"header column {i + 1} has no name", file=path)
    # Detected from the raw header: pandas would rename a duplicate to "a.1".
    dup = _first_duplicate(names)
    if dup is not None:
        raise KitError("duplicate column name in the header", file=path, field=dup)
    return names


def _read_csv(path: Path) -> tuple[pd.DataFrame, dict]:
    raw = path.read_bytes()
    if not raw.strip():
        raise KitError("empty file", file=path)
    text = _decode_text(raw, path)
    names = _csv_header(text, path)
    sidecar = _read_sidecar_file(sidecar_path(path))
    df = _csv_fast(text, names)
    if df is not None:
        try:
            return validate_frame(df, path), sidecar
        except KitError:
            pass  # the strict pass below names the line precisely
    return validate_frame(_csv_strict(text, names, path), path), sidecar


def _csv_fast(text: str, names: list[str]) -> pd.DataFrame | None:
    """pandas' C parser when the file is plain (no quotes, every line with the header's
    field count); None sends the file to the strict pass."""
    if '"' in text or "\r" in text.replace("\r\n", "\n"):
        return None
    n_sep = len(names) - 1
    lines = text.split("\n")[1:]
    if any(ln.count(",") != n_sep for ln in lines if ln.strip()):
        return None
    try:
        return pd.read_csv(io.StringIO(text), header=None, skiprows=1, names=names, index_col=False,
                           engine="c", skip_blank_lines=True, dtype=None)
    except Exception:  # noqa: BLE001 -- any parser failure goes to the strict pass
        return None


def _csv_strict(text: str, names: list[str], path: Path) -> pd.DataFrame:
    """Python's csv module, field by field: names the line of a truncated row or bad cell."""
    n = len(names)
    req_idx = {names.index(c): c for c in REQUIRED_COLUMNS if c in names}
    cols: list[list[Any]] = [[] for _ in range(n)]
    reader = csv.reader(io.StringIO(text, newline=""))
    row = 0
    try:
        next(reader)
        for fields in reader:
            line = reader.line_num
            if not fields or (len(fields) == 1 and not fields[0].strip()):
                continue  # blank line (pandas skips them too)
            row += 1
            if len(fields) != n:
                what = "truncated line" if len(fields) < n else "extra fields"
                raise KitError(f"{what}: {len(fields)} fields, the header has {n} (line {line})", file=path,
                               row=row)
            for i, cell in enumerate(fields):
                if i in req_idx:
                    try:
                        x = parse_number(cell)
                    except ValueError:
                        raise KitError(f"non-numeric value (line {line})", file=path, field=req_idx[i], row=row,
                                       value=short_value(cell)) from None
                    if not math.isfinite(x):
                        raise KitError(f"non-finite value (line {line})", file=path, field=req_idx[i], row=row,
                                       value=short_value(cell))
                    cols[i].append(x)
                else:
                    cols[i].append(cell)
    except csv.Error as exc:
        raise KitError(f"CSV syntax error near line {reader.line_num}: {exc}", file=path, row=row + 1) from None
    data: dict[str, Any] = {}
    for i, name in enumerate(names):
        if i in req_idx:
            data[name] = np.asarray(cols[i], dtype=float)
        else:
            s = pd.Series(cols[i], dtype=object)
            try:
                data[name] = pd.to_numeric(s)
            except (ValueError, TypeError):
                data[name] = s.astype(str)
    return pd.DataFrame(data, columns=names)


def _read_parquet(path: Path) -> tuple[pd.DataFrame, dict]:
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(path, page_checksum_verification=True)
        schema = pf.schema_arrow
        meta = dict(schema.metadata or {})
        names = list(schema.names)
    except Exception as exc:  # noqa: BLE001 -- pyarrow's error on a malformed file
        raise KitError(f"not a readable Parquet file: {exc}", file=path) from None
    dup = _first_duplicate(names)
    if dup is not None:
        raise KitError("duplicate column name", file=path, field=dup)
    if PARQUET_META_KEY not in meta:
        raise KitError("no sidecar: the key-value metadata has no 'recording' key", file=path, field="recording")
    try:
        text = meta[PARQUET_META_KEY].decode("utf-8")
    except UnicodeDecodeError:
        raise KitError("sidecar metadata is not UTF-8", file=path, field="recording") from None
    sidecar = validate_sidecar(_parse_json_text(text, path), path)
    try:
        table = pf.read()
        df = table.to_pandas(ignore_metadata=True)
        # a frame written with its index carries it as a column: a pandas artefact, not data
        df = df[[c for c in df.columns if not str(c).startswith("__index_level_")]]
    except Exception as exc:  # noqa: BLE001
        raise KitError(f"unreadable Parquet data: {exc}", file=path) from None
    return validate_frame(df, path), sidecar


def _read_tdms(path: Path) -> tuple[pd.DataFrame, dict]:
    from nptdms import TdmsFile

    size = path.stat().st_size
    if size == 0:
        raise KitError("empty file", file=path)
    try:
        with _quiet_logger("nptdms"), TdmsFile.open(path) as tf:
            groups = {g.name: g for g in tf.groups()}
            if TDMS_GROUP not in groups:
                raise KitError(f"no group '{TDMS_GROUP}' (groups: {sorted(groups)})", file=path, field=TDMS_GROUP)
            group = groups[TDMS_GROUP]
            props = dict(group.properties)
            chans = list(group.channels())
            # A corrupt segment header can claim more values than the file holds: refuse
            # before allocating (TDMS data is stored uncompressed).
            for ch in chans:
                if len(ch) * max(1, getattr(ch.dtype, "itemsize", 1) if ch.dtype is not None else 1) > 8 * size:
                    raise KitError(f"channel claims {len(ch)} values, more than the file can hold", file=path,
                                   field=ch.name)
            data = {ch.name: ch[:] for ch in chans}
    except KitError:
        raise
    except Exception as exc:  # noqa: BLE001 -- nptdms's error on a malformed file
        raise KitError(f"not a readable TDMS file: {type(exc).__name__}: {exc}", file=path) from None
    lengths = {k: len(v) for k, v in data.items()}
    if "t_s" in lengths:
        for k, n in lengths.items():
            if n != lengths["t_s"]:
                raise KitError(f"channel has {n} values, t_s has {lengths['t_s']}", file=path, field=k)
    sidecar = validate_sidecar(_unflatten_props(props, path), path)
    df = pd.DataFrame({k: np.asarray(v) for k, v in data.items()}) if data else pd.DataFrame()
    return validate_frame(df, path), sidecar


@contextlib.contextmanager
def _quiet_logger(name: str) -> Iterator[None]:
    """nptdms logs warnings on a damaged file; the KitError (or the data) says it all."""
    import logging

    names = [n for n in list(logging.root.manager.loggerDict) if n == name or n.startswith(name + ".")]
    loggers = [logging.getLogger(n) for n in names]
    old = [lg.disabled for lg in loggers]
    for lg in loggers:
        lg.disabled = True
    try:
        yield
    finally:
        for lg, was in zip(loggers, old):
            lg.disabled = was


def _prop_value(v: object) -> object:
    if isinstance(v, np.datetime64):
        return str(v)
    if isinstance(v, np.generic):
        return v.item()
    return v


def _unflatten_props(props: dict, file: Path) -> dict:
    out: dict = {}
    for key, value in props.items():
        key = str(key)
        value = _prop_value(value)
        if key.endswith(TDMS_JSON_SUFFIX):
            key = key[: -len(TDMS_JSON_SUFFIX)]
            value = _parse_json_text(str(value), file)
        parts = key.split(".")
        node = out
        for depth, part in enumerate(parts[:-1]):
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise KitError("group property conflicts with a nested key", file=file,
                               field=".".join(parts[:depth + 1]))
            node = nxt
        if parts[-1] in node:
            raise KitError("group property conflicts with a nested key", file=file, field=key)
        node[parts[-1]] = value
    return out


def _flatten_sidecar(sidecar: dict, file: Path, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in sidecar.items():
        if "." in key or key.endswith(TDMS_JSON_SUFFIX):
            raise KitError(f"sidecar key cannot be stored in TDMS (contains '.' or ends '{TDMS_JSON_SUFFIX}')",
                           file=file, field=prefix + key)
        name = prefix + key
        if isinstance(value, dict) and value:
            out.update(_flatten_sidecar(value, file, name + "."))
        elif isinstance(value, (str, bool, int, float)):
            out[name] = value
        else:  # list, None, {}
            out[name + TDMS_JSON_SUFFIX] = json.dumps(value, allow_nan=False)
    return out


# ---------------------------------------------------------------- writing

def write_recording(df: pd.DataFrame, sidecar: dict, path: str | Path) -> Recording:
    """Validate, then write atomically by suffix; returns the Recording as validated.

    ``.csv`` also writes ``NAME.json``: both go to temporaries first and are renamed
    only when both are complete (CSV first, then the sidecar).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise KitError(f"unknown recording suffix '{path.suffix}' (expected {', '.join(SUFFIXES)})", file=path)
    sidecar = validate_sidecar(_plain(sidecar), path)
    clean = validate_frame(df, path)
    writer = {".csv": _write_csv, ".parquet": _write_parquet, ".tdms": _write_tdms}[suffix]
    try:
        writer(clean, sidecar, path)
    except OSError as exc:  # unwritable folder, disk full: nothing was renamed into place
        raise KitError(f"cannot write: {exc.strerror or exc}", file=exc.filename or path) from None
    return Recording(data=clean, sidecar=sidecar, path=path)


def _plain(obj: object) -> object:
    """numpy scalars and tuples in a sidecar built by code, as the JSON types they stand for."""
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _write_csv(df: pd.DataFrame, sidecar: dict, path: Path) -> None:
    text = json.dumps(sidecar, indent=2, allow_nan=False) + "\n"
    with contextlib.ExitStack() as stack:
        tmp_json = stack.enter_context(atomic_path(sidecar_path(path)))
        tmp_csv = stack.enter_context(atomic_path(path))  # exits first: CSV renamed, then JSON
        # repr-precision floats: reading back gives the same doubles
        df.to_csv(tmp_csv, index=False, lineterminator="\n", float_format=None)
        tmp_json.write_text(text, encoding="utf-8")


def _write_parquet(df: pd.DataFrame, sidecar: dict, path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = {k: v for k, v in (table.schema.metadata or {}).items() if k != b"pandas"}
    meta[PARQUET_META_KEY] = json.dumps(sidecar, allow_nan=False).encode("utf-8")
    table = table.replace_schema_metadata(meta)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, write_page_checksum=True)  # lets a reader detect a damaged page


def _write_tdms(df: pd.DataFrame, sidecar: dict, path: Path) -> None:
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter, types

    props: dict[str, object] = {}
    for k, v in _flatten_sidecar(sidecar, path).items():
        if isinstance(v, bool):
            props[k] = types.Boolean(v)
        elif isinstance(v, int):
            props[k] = types.Int32(v) if -(1 << 31) <= v < (1 << 31) else types.Int64(v)
        else:
            props[k] = v
    objects: list = [RootObject(properties={}), GroupObject(TDMS_GROUP, properties=props)]
    for name in df.columns:
        col = df[name]
        arr = col.to_numpy()
        if arr.dtype == object:
            arr = col.astype(str).to_numpy()
        objects.append(ChannelObject(TDMS_GROUP, str(name), arr))
    with atomic_path(path) as tmp:
        with TdmsWriter(str(tmp)) as writer:
            writer.write_segment(objects)


def iter_columns() -> Iterator[tuple[str, str]]:
    """(column, unit) pairs of the spec, in order."""
    yield from REQUIRED_COLUMNS.items()
