"""Reader for the FDA mock-circulatory-loop CSV layout -> `LoopRecording`.

Layout (dbp-osel/MCLGenerated.CO.Database): four numeric columns, time (s),
central flow (mL/s), central pressure (mmHg), peripheral pressure (mmHg),
usually no header, 1 kHz. Also accepted: one header line, ';' or tab or
blank separated columns, any duration. Every defect is a `KitError` naming the
file, the 1-based line, the column and the value. Never: guess a missing value,
resample, or filter here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ref.errors import KitError
from verify.diagnose.loop_recording import LoopRecording

COLUMNS = ("t_s", "q_in_mLs", "p_central_mmHg", "p_peripheral_mmHg")
# Column names of a bench recording (recording-format.md): such a file is not in this layout.
_BENCH_NAMES = {"p_fluid_mmHg", "p_air_mmHg", "w_mm", "q_in_Lmin", "u_valve_mV"}
# CHOICE: sampling may jitter by up to 25 % of the median step (logger timestamps
# rounded to 1 ms); more than that is an irregular grid the engine cannot use.
_DT_TOLERANCE = 0.25
MIN_DURATION_S = 4.0


def _split(line: str) -> list[str]:
    if "," in line:
        return [f.strip() for f in line.split(",")]
    if ";" in line:
        return [f.strip() for f in line.split(";")]
    return line.split()


def _is_number(tok: str) -> bool:
    try:
        float(tok)
        return True
    except ValueError:
        return False


def sniff_layout(path: str | Path) -> str:
    """'fda' (4 numeric columns, optional non-bench header), 'bench' (recording-format.md) or 'unknown'."""
    path = Path(path)
    if path.suffix.lower() in (".parquet", ".tdms") or path.with_suffix(".json").exists():
        return "bench"
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as fh:
            head = [ln for ln in (fh.readline() for _ in range(12)) if ln.strip()]
    except OSError:
        return "unknown"
    if not head:
        return "unknown"
    first = _split(head[0])
    if not all(_is_number(f) for f in first):
        if set(first) & _BENCH_NAMES or "t_s" in first and len(first) > 4:
            return "bench"
        head = head[1:]
    if head and all(len(_split(h)) == 4 and all(_is_number(f) for f in _split(h)) for h in head):
        return "fda"
    return "unknown"


def read_fda_csv(path: str | Path) -> LoopRecording:
    """Read and validate one FDA-layout CSV file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise KitError("no such file", file=path) from None
    except UnicodeDecodeError as exc:
        raise KitError(f"not a text file ({exc.reason} at byte {exc.start})", file=path) from None
    except OSError as exc:
        raise KitError(f"cannot read: {exc.strerror}", file=path) from None

    lines = text.splitlines()
    rows = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip()]
    if not rows:
        raise KitError("empty file: expected 4 columns " + ", ".join(COLUMNS), file=path)
    header = None
    first = _split(rows[0][1])
    if not all(_is_number(f) for f in first):
        if any(_is_number(f) for f in first if f):
            bad = next(f for f in first if not _is_number(f))
            col = COLUMNS[first.index(bad)] if first.index(bad) < 4 else f"column {first.index(bad) + 1}"
            raise KitError("non-numeric value", file=path, row=rows[0][0], field=col, value=bad)
        if set(first) & _BENCH_NAMES:
            raise KitError("this is a bench recording (recording-format.md), not the FDA layout",
                           file=path, row=rows[0][0], field="header", value=",".join(first))
        header = first
        rows = rows[1:]
    if header is not None and len(header) != 4:
        raise KitError(f"header has {len(header)} columns, expected 4 ({', '.join(COLUMNS)})",
                       file=path, row=rows[0][0] - 1 if rows else 1, field="header", value=",".join(header))
    if not rows:
        raise KitError("no data rows", file=path)

    fields = [_split(ln) for _, ln in rows]
    for (lineno, _), f in zip(rows, fields):
        if len(f) != 4:
            raise KitError(f"{len(f)} columns, expected 4 ({', '.join(COLUMNS)})", file=path, row=lineno,
                           field=COLUMNS[len(f)] if len(f) < 4 else f"column {len(f)}",
                           value="missing" if len(f) < 4 else f[4])
    tokens = np.array(fields, dtype=object)
    try:
        data = tokens.astype(float)
    except ValueError:
        data = None
        for (lineno, _), f in zip(rows, fields):
            for j, tok in enumerate(f):
                if tok == "":
                    raise KitError("missing value", file=path, row=lineno, field=COLUMNS[j], value="")
                if not _is_number(tok):
                    raise KitError("non-numeric value", file=path, row=lineno, field=COLUMNS[j], value=tok)
        raise AssertionError("unreachable: float conversion failed without a bad token")
    bad = ~np.isfinite(data)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise KitError("non-finite value", file=path, row=rows[i][0], field=COLUMNS[j], value=fields[i][j])

    t = data[:, 0]
    if t.size < 2:
        raise KitError("fewer than 2 samples", file=path)
    dt = np.diff(t)
    nonincr = np.flatnonzero(dt <= 0)
    if nonincr.size:
        i = int(nonincr[0]) + 1
        raise KitError("time is not strictly increasing", file=path, row=rows[i][0], field="t_s",
                       value=fields[i][0])
    dt_med = float(np.median(dt))
    irregular = np.flatnonzero(np.abs(dt - dt_med) > _DT_TOLERANCE * dt_med)
    if irregular.size:
        i = int(irregular[0]) + 1
        raise KitError(f"irregular sampling: step {dt[i - 1]:.6g} s against the median {dt_med:.6g} s "
                       "(a gap or a jump in time)", file=path, row=rows[i][0], field="t_s", value=fields[i][0])
    if t[-1] - t[0] < MIN_DURATION_S:
        raise KitError(f"recording lasts {t[-1] - t[0]:.3g} s; the diagnosis needs at least "
                       f"{MIN_DURATION_S:g} s (several beats)", file=path, field="t_s", value=fields[-1][0])
    # Uniform grid: the engine works on t0 + k*dt (sub-tolerance jitter is timestamp rounding).
    t_uniform = t[0] + dt_med * np.arange(t.size)
    return LoopRecording(t_s=t_uniform, q_in_mLs=data[:, 1].copy(), p_central_mmHg=data[:, 2].copy(),
                         p_peripheral_mmHg=data[:, 3].copy(), source=str(path),
                         meta={"layout": "fda-mcl", "header": header, "fs_hz": 1.0 / dt_med})


def write_fda_csv(rec: LoopRecording, path: str | Path) -> None:
    """Write a recording in the FDA layout (no header), atomically."""
    from ref.atomic import atomic_path

    arr = np.column_stack([rec.t_s, rec.q_in_mLs, rec.p_central_mmHg, rec.p_peripheral_mmHg])
    with atomic_path(path) as tmp:
        np.savetxt(tmp, arr, delimiter=",", fmt=["%.4f", "%.2f", "%.2f", "%.2f"])


BUNDLED_FILES = ("NV_step1_COresolution.csv", "NV_step2_COresolution.csv", "HD_step1_COresolution.csv",
                 "CS_step1_COresolution.csv")


def bundled_fda_dir() -> Path | None:
    """Where the bundled FDA files are: $COMPLIANCE_FDA_DIR, data/fda-mcl/ in the repo, or ../shared/data/fda-mcl/."""
    import os

    root = Path(__file__).resolve().parents[2]
    cands = [os.environ.get("COMPLIANCE_FDA_DIR"), root / "data" / "fda-mcl", root.parent / "shared" / "data" / "fda-mcl"]
    for c in cands:
        if c and Path(c).is_dir() and any((Path(c) / f).exists() for f in BUNDLED_FILES):
            return Path(c)
    return None


# Files of the same database that ../shared/data/fda-mcl/ does not hold: the first EXCERPT_S seconds of
# each, copied as stored (data/fda-mcl-excerpts/README.md), with the database path it came from. They are
# the check that what the diagnosis finds on the four bundled files holds on others.
EXCERPT_S = 12.5
EXCERPT_FILES = {
    "NV_step10_COresolution_first12.5s.csv": "COres/normovolemic/NV_step10_COresolution.csv",
    "HD_step10_COresolution_first12.5s.csv": "COres/hyperdynamic/HD_step10_COresolution.csv",
    "CS_step10_COresolution_first12.5s.csv": "COres/cardiogenic_shock/CS_step10_COresolution.csv",
    "NV_step20_COresolution_first12.5s.csv": "COres/normovolemic/NV_step20_COresolution.csv",
    "HD_step20_COresolution_first12.5s.csv": "COres/hyperdynamic/HD_step20_COresolution.csv",
    "CS_step20_COresolution_first12.5s.csv": "COres/cardiogenic_shock/CS_step20_COresolution.csv",
}


def excerpt_fda_dir() -> Path:
    """data/fda-mcl-excerpts/ in the repo (committed; no other place holds them)."""
    return Path(__file__).resolve().parents[2] / "data" / "fda-mcl-excerpts"
