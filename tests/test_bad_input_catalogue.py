"""The catalogue of bad input to the kit (issue 7; listed in docs/bad_input.md).

Each case feeds one kind of bad input to the real CLI (``verify.cli.main``, the entry point of
``.venv/bin/compliance``) and checks: the exit code is non-zero (2 for bad input), the one-line
message names the file, the field and the value, and nothing is half-written -- an output that
existed before the failing command is byte-identical afterwards and no temporary file is left
beside it. One case also runs the installed ``compliance`` executable in a subprocess with a PATH
that lacks the C compiler.
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import pytest

from verify.cli import main

ROOT = Path(__file__).resolve().parents[1]
OLD = b"previous output, must survive\n"


@dataclass
class Case:
    kind: str
    argv: list[str]
    needles: list[str]  # each must appear in stderr (file, field, value)
    outputs: list[Path] = field(default_factory=list)  # pre-created; must be byte-identical afterwards
    rc: int = 2


def _frame(n: int = 40) -> pd.DataFrame:
    from ref.recording import REQUIRED_COLUMNS

    rng = np.random.default_rng(0)
    cols = {c: rng.normal(100, 5, n) for c in REQUIRED_COLUMNS}
    cols.update(t_s=np.arange(n) / 512.0, enabled=np.ones(n, dtype=int))
    return pd.DataFrame(cols)


def _good_csv(d: Path, name: str = "rec") -> Path:
    from ref.recording import FORMAT_ID, write_recording

    p = d / f"{name}.csv"
    write_recording(_frame(), {"format": FORMAT_ID, "sample_rate_hz": 512}, p)
    return p


def _edit_cell(p: Path, row: int, col: str, value: str) -> None:
    """Set data row ``row`` (counted from 1 under the header, as the recording spec counts) of ``col``."""
    lines = p.read_text().splitlines()
    hdr = lines[0].split(",")
    cells = lines[row].split(",")
    cells[hdr.index(col)] = value
    lines[row] = ",".join(cells)
    p.write_text("\n".join(lines) + "\n")


def _preexisting(p: Path) -> Path:
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(OLD)
    return p


def _schedule(d: Path, text_edit: Callable[[str], str], name: str = "bad.toml") -> Path:
    p = d / name
    p.write_text(text_edit((ROOT / "ref" / "data" / "staircase.toml").read_text()))
    return p


def _stimulus(d: Path) -> Path:
    from golden.stimulus import CODEC_RAW, Stimulus, write_stimulus

    stim = Stimulus(adc=np.full((20, 3), 512, dtype=np.uint16), host_offsets=np.zeros(21, dtype=np.int64),
                    host=b"")
    return write_stimulus(d / "s.stim", stim, CODEC_RAW)


# ---- the cases -------------------------------------------------------------------------------------
def c_missing(d: Path) -> Case:
    return Case("missing file", ["recording", "convert", str(d / "absent.csv"), str(_preexisting(d / "o.parquet"))],
                ["absent.csv", "not found"], [d / "o.parquet"])


def c_empty(d: Path) -> Case:
    (d / "e.csv").write_bytes(b"")
    (d / "e.json").write_text('{"format": "compliance-recording/1", "sample_rate_hz": 512}')
    return Case("empty file", ["recording", "convert", str(d / "e.csv"), str(_preexisting(d / "o.tdms"))],
                ["e.csv", "empty"], [d / "o.tdms"])


def c_truncated(d: Path) -> Case:
    from ref.recording import FORMAT_ID, write_recording

    p = d / "t.parquet"
    write_recording(_frame(), {"format": FORMAT_ID, "sample_rate_hz": 512}, p)
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    return Case("truncated file", ["recording", "convert", str(p), str(_preexisting(d / "o.csv"))],
                ["t.parquet", "Parquet"], [d / "o.csv", d / "o.json"])


def c_wrong_type(d: Path) -> Case:
    p = _good_csv(d)
    _edit_cell(p, 7, "p_fluid_mmHg", "high")
    return Case("wrong type (text in a numeric column)",
                ["recording", "convert", str(p), str(_preexisting(d / "o.parquet"))],
                ["rec.csv", "'p_fluid_mmHg'", "row 7", "'high'"], [d / "o.parquet"])


def c_unit_range(d: Path) -> Case:
    p = _good_csv(d)
    _edit_cell(p, 3, "enabled", "2")
    return Case("value outside its unit's range (enabled not 0/1)",
                ["recording", "convert", str(p), str(_preexisting(d / "o.parquet"))],
                ["rec.csv", "'enabled'", "row 3", "2.0"], [d / "o.parquet"])


def c_nan(d: Path) -> Case:
    p = _good_csv(d)
    _edit_cell(p, 5, "w_mm", "nan")
    return Case("NaN", ["recording", "convert", str(p), str(_preexisting(d / "o.parquet"))],
                ["rec.csv", "'w_mm'", "row 5", "non-finite"], [d / "o.parquet"])


def c_time(d: Path) -> Case:
    p = _good_csv(d)
    _edit_cell(p, 10, "t_s", "0.001")
    return Case("non-monotonic time", ["recording", "convert", str(p), str(_preexisting(d / "o.parquet"))],
                ["rec.csv", "'t_s'", "row 10", "not strictly increasing"], [d / "o.parquet"])


def c_dup_columns(d: Path) -> Case:
    p = _good_csv(d)
    lines = p.read_text().splitlines()
    lines[0] = lines[0].replace("w_mm", "p_air_mmHg")
    p.write_text("\n".join(lines) + "\n")
    return Case("duplicate columns", ["recording", "convert", str(p), str(_preexisting(d / "o.parquet"))],
                ["rec.csv", "duplicate", "'p_air_mmHg'"], [d / "o.parquet"])


def c_sidecar_key(d: Path) -> Case:
    p = _good_csv(d)
    p.with_suffix(".json").write_text('{"format": "compliance-recording/1"}')
    return Case("sidecar missing a required key", ["recording", "convert", str(p), str(_preexisting(d / "o.tdms"))],
                ["rec.json", "'sample_rate_hz'"], [d / "o.tdms"])


def c_sidecar_type(d: Path) -> Case:
    p = _good_csv(d)
    p.with_suffix(".json").write_text('{"format": "compliance-recording/1", "sample_rate_hz": "fast"}')
    return Case("sidecar value of the wrong type", ["recording", "check", str(p)],
                ["rec.json", "'sample_rate_hz'", "'fast'"])


def c_suffix(d: Path) -> Case:
    p = _good_csv(d)
    return Case("unknown output format", ["recording", "convert", str(p), str(_preexisting(d / "o.xlsx"))],
                ["o.xlsx", ".xlsx"], [d / "o.xlsx"])


def c_stimulus(d: Path) -> Case:
    s = _stimulus(d)
    b = bytearray(s.read_bytes())
    meta_len = struct.unpack_from("<I", b, 20)[0]
    b[24 + meta_len + 3] = 0x7F  # tick 0, adc_air high byte: 512 = 0x0200 becomes 0x7F00 = 32512 > 1023
    s.write_bytes(bytes(b))
    return Case("corrupted stimulus file (ADC code above 1023)",
                ["golden", "run", "--engine", "model", "--stimulus", str(s), "--out", str(_preexisting(d / "r.vec"))],
                ["s.stim", "'adc_air'", "row 0", "32512"], [d / "r.vec"])


def c_vectors(d: Path) -> Case:
    from golden.vectors import CODEC_RAW, encode_vectors

    rec = struct.pack("<HihhhHhhB", 1972, 0, 100, 3200, 3100, 0, 5000, 100, 0) * 10  # 19-byte records
    a = d / "a.vec"
    a.write_bytes(encode_vectors(10, rec, {}, CODEC_RAW))
    b = d / "b.vec"
    b.write_bytes(encode_vectors(10, rec, {}, CODEC_RAW)[:-7])  # last record cut short
    return Case("corrupted vector file (truncated record)", ["golden", "diff", str(a), str(b)],
                ["b.vec", "'stream_len'", "190", "truncated"])


def c_manifest(d: Path) -> Case:
    v = d / "vectors"
    v.mkdir()
    (v / "manifest.json").write_text('{"format": "golden-manifest/1", "sets": [')
    return Case("corrupted manifest", ["golden", "check", "--vectors", str(v), "--no-rerun"],
                ["manifest.json", "not JSON"])


def c_setpoint(d: Path) -> Case:
    p = _schedule(d, lambda t: t.replace("slope_mL_per_mmHg = 1.6", "slope_mL_per_mmHg = 7.5"))
    out = d / "sim"
    _preexisting(out / "summary.json")
    return Case("out-of-range set point (slope 7.5 mL/mmHg)", ["simulate", "--config", str(p), "--out", str(out)],
                ["bad.toml", "events[1].slope_mL_per_mmHg", "7.5"], [out / "summary.json"])


def c_qformat(d: Path) -> Case:
    p = _schedule(d, lambda t: t + '\n[[events]]\nt_s = 40.0\naction = "set_integrator"\nvalue_mV = 1e9\n')
    out = d / "sim"
    _preexisting(out / "summary.json")
    return Case("out-of-range Q-format constant (integrator beyond Q12.19's +-2500-code limit)",
                ["simulate", "--config", str(p), "--out", str(out)],
                ["bad.toml", "events[3].value_mV", "1000000000"], [out / "summary.json"])


def c_unknown_key(d: Path) -> Case:
    p = _schedule(d, lambda t: t.replace("duration_s = 48.0", "duration_s = 48.0\ndurration_s = 4"))
    return Case("unknown key in a config file", ["simulate", "--config", str(p), "--out", str(d / "sim2")],
                ["bad.toml", "'durration_s'", "value 4"])


def c_calibration(d: Path) -> Case:
    from ref.membrane_calibration import example_calibration_csv

    lines = example_calibration_csv().splitlines()
    i = next(k for k, ln in enumerate(lines) if ln and ln[0].isdigit())
    lines[i + 2] = lines[i + 2].split(",")[0] + ",abc"
    p = d / "cal.csv"
    p.write_text("\n".join(lines) + "\n")
    return Case("calibration file with a bad cell", ["membrane", "--calibrate", str(p)],
                ["cal.csv", "'w_mm'", "'abc'", "row "])


def c_poisson(d: Path) -> Case:
    return Case("out-of-range physical parameter (Poisson ratio 0.7)", ["membrane", "--poisson", "0.7"],
                ["'--poisson'", "'0.7'"])


def c_not_utf8(d: Path) -> Case:
    p = d / "bin.toml"
    p.write_bytes(b"duration_s = 4.0\n# \xff\xfe\n")  # (raised UnicodeDecodeError until PLANT's 02:1x fix)
    return Case("config file that is not UTF-8 text", ["simulate", "--config", str(p), "--out", str(d / "o")],
                ["bin.toml", "UTF-8", "byte"])


def c_manifest_not_utf8(d: Path) -> Case:
    v = d / "vectors"
    v.mkdir()
    (v / "manifest.json").write_bytes(b'{"format": "\xff"}')
    return Case("manifest that is not UTF-8 text", ["golden", "check", "--vectors", str(v), "--no-rerun"],
                ["manifest.json"])


def c_layout(d: Path) -> Case:
    p = d / "x.csv"
    p.write_text("a,b\n1,2\n")
    out = d / "dg"
    _preexisting(out / "diagnosis.json")
    return Case("recording in an unknown layout (diagnosis)", ["diagnose", "--out", str(out), str(p)],
                ["x.csv", "layout"], [out / "diagnosis.json"])


def c_unknown_name(d: Path) -> Case:
    p = _good_csv(d)
    return Case("unknown model name (argparse)", ["diagnose", "--out", str(d / "dg"), "--nominal", "windkessel9",
                                                   str(p)], ["--nominal", "windkessel9"])


def c_unknown_effect(d: Path) -> Case:
    out = d / "sy"
    _preexisting(out / "truth.json")
    return Case("unknown effect name (synthesis)", ["synth", "--effect", "warp_drive", "--seed", "1", "--out",
                                                    str(out)], ["--effect", "warp_drive", "air_leak"],
                [out / "truth.json"])


def c_bench_too_short(d: Path) -> Case:
    p = d / "run.csv"
    p.write_text("t_s,p_fluid_mmHg,p_air_mmHg,w_mm,q_in_Lmin,u_valve_mV,slope_mL_per_mmHg,intercept_mL,enabled\n"
                 "0,1,2,3,4,5,6,7,1\n")
    (d / "run.json").write_text('{"format": "compliance-recording/1", "sample_rate_hz": 512}')
    out = d / "dg"
    _preexisting(out / "diagnosis.json")
    return Case("bench recording too short for the chamber diagnosis", ["diagnose", "--out", str(out), str(p)],
                ["run.csv", "t_s", "too short"], [out / "diagnosis.json"])


CASES: dict[str, Callable[[Path], Case]] = {f.__name__[2:]: f for f in (
    c_unknown_effect, c_bench_too_short,
    c_missing, c_empty, c_truncated, c_wrong_type, c_unit_range, c_nan, c_time, c_dup_columns, c_sidecar_key,
    c_sidecar_type, c_suffix, c_stimulus, c_vectors, c_manifest, c_setpoint, c_qformat, c_unknown_key,
    c_calibration, c_poisson, c_unknown_name, c_not_utf8, c_manifest_not_utf8, c_layout)}
# Cases a reader still fails (strict xfail: flips to a failure once the owner fixes it). Empty now:
# manifest_not_utf8 (UnicodeDecodeError, a traceback from `compliance golden check`) was fixed by FIRMWARE.
KNOWN: dict[str, str] = {}


def _listing(dirs: set[Path]) -> dict[Path, list[str]]:
    return {p: sorted(x.name for x in p.iterdir()) for p in dirs if p.is_dir()}


def _run_cli(argv: list[str], capsys) -> tuple[int, str]:
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse errors exit 2 with usage on stderr
        rc = int(exc.code or 0)
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.xfail(strict=True, reason=KNOWN[n]))
                                  if n in KNOWN else n for n in sorted(CASES)])
def test_bad_input(name: str, tmp_path: Path, capsys) -> None:
    case = CASES[name](tmp_path)
    before = {p: p.read_bytes() for p in case.outputs if p.exists()}
    dirs = {p.parent for p in case.outputs} | {tmp_path}
    listing = _listing(dirs)
    rc, err = _run_cli(case.argv, capsys)
    assert rc == case.rc, f"{case.kind}: exit {rc}, stderr: {err}"
    for needle in case.needles:
        assert needle in err, f"{case.kind}: message does not name {needle!r}: {err}"
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) <= 3, f"{case.kind}: not a short message: {err}"
    for p, data in before.items():
        assert p.read_bytes() == data, f"{case.kind}: {p} was changed"
    assert _listing(dirs) == listing, f"{case.kind}: files appeared or vanished: {_listing(dirs)} vs {listing}"


def test_catalogue_size() -> None:
    assert len(set(CASES) - set(KNOWN)) + 1 >= 15  # + the toolchain case below


def test_doc_lists_every_case() -> None:
    doc = (ROOT / "docs" / "bad_input.md").read_text()
    for name, make in CASES.items():
        assert f"`{name}`" in doc, f"docs/bad_input.md does not list case {name}"
    assert "`missing_toolchain`" in doc


def test_missing_toolchain(tmp_path: Path) -> None:
    """`compliance golden run --engine firmware` with a PATH that has no C compiler: exit 2, the message names
    the compiler, the previous result is untouched (real executable, subprocess)."""
    exe = ROOT / ".venv" / "bin" / "compliance"
    if not exe.exists():
        from tests.conftest import IN_CI

        (pytest.fail if IN_CI else pytest.skip)("no .venv/bin/compliance (run make setup)")
    s = _stimulus(tmp_path)
    out = _preexisting(tmp_path / "r.vec")
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in ("python3", "python"):  # keep the interpreter reachable; drop compilers
        w = shutil.which(tool)
        if w:
            (bin_dir / tool).symlink_to(w)
    env = dict(os.environ, PATH=str(bin_dir))
    proc = subprocess.run([str(exe), "golden", "run", "--engine", "firmware", "--stimulus", str(s), "--out",
                           str(out)], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "gcc" in proc.stderr and "PATH" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert out.read_bytes() == OLD
    assert sorted(x.name for x in tmp_path.iterdir()) == ["bin", "r.vec", "s.stim"]


