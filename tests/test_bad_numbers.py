"""Numbers no reader may choke on: huge JSON/TOML integers, deep nesting, booleans for 0/1, volumes
that overflow a fit. Each must be a KitError (exit 2) naming the file, the field and the value."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ref.errors import KitError
from verify.cli import main

HUGE = int("1" + "0" * 400)  # fits JSON and TOML, overflows float()
HUGE_TEXT = "1" + "0" * 400
TOO_LONG_TEXT = "1" + "0" * 5000  # beyond Python's 4300-digit int-conversion limit
SHORT = "1" + "0" * 19 + "..."  # how a message abbreviates HUGE

HEADER = "t_s,p_fluid_mmHg,p_air_mmHg,w_mm,q_in_Lmin,u_valve_mV,slope_mL_per_mmHg,intercept_mL,enabled"


def _csv(tmp_path: Path, enabled: tuple[str, ...] = ("1", "0", "1"), sidecar: str | None = None,
         p_fluid: str = "80.0") -> Path:
    rows = [f"{0.01 * i:.2f},{p_fluid if i == 0 else '80.0'},5.0,1.0,0.5,100.0,1.2,100.0,{en}"
            for i, en in enumerate(enabled)]
    path = tmp_path / "rec.csv"
    path.write_text(HEADER + "\n" + "\n".join(rows) + "\n")
    path.with_suffix(".json").write_text(sidecar or '{"format": "compliance-recording/1", "sample_rate_hz": 512}')
    return path


def _cli_error(argv: list[str], capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    return err


# ---- 1: a huge integer in a sidecar (JSON file and Parquet metadata)

@pytest.mark.parametrize("key, field", [("sample_rate_hz", "sample_rate_hz"), ("pump", "pump.rate_bpm")])
def test_huge_sidecar_integer_is_named(tmp_path, capsys, key, field):
    side = {"format": "compliance-recording/1", "sample_rate_hz": 512}
    side[key] = HUGE if key == "sample_rate_hz" else {"rate_bpm": HUGE}
    path = _csv(tmp_path, sidecar=json.dumps(side))
    err = _cli_error(["recording", "check", str(path)], capsys)
    assert "rec.json" in err and f"'{field}'" in err and SHORT in err and "out of range" in err
    assert HUGE_TEXT not in err  # abbreviated


def test_huge_sidecar_integer_in_parquet_metadata(tmp_path, capsys):
    import pyarrow.parquet as pq

    from ref.recording import PARQUET_META_KEY, read_recording, write_recording

    good = read_recording(_csv(tmp_path))
    out = tmp_path / "r.parquet"
    write_recording(good.data, good.sidecar, out)
    assert read_recording(out).sample_rate_hz == 512.0  # good input still passes
    table = pq.read_table(out)
    meta = {**table.schema.metadata,
            PARQUET_META_KEY: f'{{"format": "compliance-recording/1", "sample_rate_hz": {HUGE_TEXT}}}'.encode()}
    pq.write_table(table.replace_schema_metadata(meta), out)
    err = _cli_error(["recording", "check", str(out)], capsys)
    assert "r.parquet" in err and "'sample_rate_hz'" in err and SHORT in err


def test_sidecar_integer_beyond_int64_is_refused_on_write(tmp_path):
    from ref.recording import read_recording, write_recording

    good = read_recording(_csv(tmp_path))
    with pytest.raises(KitError, match="int64") as ei:  # TDMS would fail with struct.error
        write_recording(good.data, {**good.sidecar, "serial": [1, {"n": 2**64}]}, tmp_path / "o.tdms")
    assert ei.value.field == "serial[1].n" and ei.value.value == 2**64
    assert not (tmp_path / "o.tdms").exists()


# ---- 2: an integer beyond the int-conversion limit, and deep nesting, in every JSON reader

def test_too_long_integer_in_sidecar(tmp_path, capsys):
    path = _csv(tmp_path, sidecar=f'{{"format": "compliance-recording/1", "sample_rate_hz": {TOO_LONG_TEXT}}}')
    err = _cli_error(["recording", "check", str(path)], capsys)
    assert "rec.json" in err and "not valid JSON" in err and "number out of range" in err
    # the key it is the value of, and where it stands (the parser stops before it knows)
    assert "'sample_rate_hz'" in err and "line 1, column 56" in err


def test_too_long_integer_location_skips_strings_floats_and_lists(tmp_path):
    from ref.user_values import parse_json_text

    digits = "9" * 5000
    text = f'{{"note": "{digits}x", "f": {digits}.5,\n "xs": [1, {TOO_LONG_TEXT}]}}'
    with pytest.raises(KitError, match="line 2, column 12") as ei:  # the list's integer, not the others
        parse_json_text(text, tmp_path / "a.json")
    assert ei.value.field is None  # a value in a list has no key of its own
    with pytest.raises(KitError) as ei:  # a caller's field (JSON inside a header) stays the one named
        parse_json_text(f'{{"n": {TOO_LONG_TEXT}}}', tmp_path / "a.vec", field="meta")
    assert ei.value.field == "meta"


@pytest.mark.parametrize("suffix, text", [
    (".json", f'{{"duration_s": {TOO_LONG_TEXT}}}'),
    (".toml", f"duration_s = {TOO_LONG_TEXT}\n"),
    (".json", '{"duration_s": ' + "[" * 100_000 + "]" * 100_000 + "}"),
    (".toml", "duration_s = " + "[" * 5000 + "]" * 5000 + "\n"),
])
def test_schedule_parser_limits(tmp_path, suffix, text):
    from ref.schedule import load_schedule

    path = tmp_path / f"s{suffix}"
    path.write_text(text)
    with pytest.raises(KitError, match=f"not valid {suffix[1:].upper()}") as ei:
        load_schedule(path)
    assert ei.value.file == str(path)


def test_too_long_integer_in_curve_file(tmp_path, capsys):
    path = tmp_path / "c.json"
    path.write_text(f'{{"kind": "arctan", "vm_mL": {TOO_LONG_TEXT}, "p0_mmHg": 90, "p1_mmHg": 50}}')
    err = _cli_error(["curve", "check", str(path)], capsys)
    assert "c.json" in err and "number out of range" in err


# ---- 3: a huge integer in a schedule

@pytest.mark.parametrize("text, field", [
    (f"duration_s = {HUGE_TEXT}\n", "duration_s"),
    (f"duration_s = 1.0\n[[events]]\nt_s = 0.5\naction = 'set_integrator'\nvalue_mV = {HUGE_TEXT}\n",
     "events[0].value_mV"),
    (f"duration_s = 1.0\n[[events]]\nt_s = 0.5\naction = 'set_integrator'\nvalue_mV = -{HUGE_TEXT}\n",
     "events[0].value_mV"),
    (f"duration_s = 1.0\n[[events]]\nt_s = 0.5\naction = 'set_nonlinear_curve'\np_mmHg = [0, {HUGE_TEXT}]\n"
     "v_mL = [60, 70]\n", "events[0].p_mmHg[1]"),
    (f"duration_s = 1.0\nseed = {HUGE_TEXT}\n", "seed"),
])
def test_huge_schedule_number(tmp_path, text, field):
    from ref.schedule import load_schedule

    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(KitError) as ei:
        load_schedule(path)
    msg = str(ei.value)
    assert str(path) in msg and f"'{field}'" in msg and "0" * 15 + "..." in msg and HUGE_TEXT not in msg
    if "p_mmHg" not in field:
        assert "out of range" in msg


def test_good_schedule_still_loads(tmp_path):
    from ref.schedule import load_schedule

    path = tmp_path / "s.toml"
    path.write_text("duration_s = 1.0\n[[events]]\nt_s = 0.5\naction = 'set_integrator'\nvalue_mV = 100\n")
    sch = load_schedule(path)
    assert sch.duration_s == 1.0 and sch.events[0][2] == 100.0


# ---- 4: a huge integer in a curve file

@pytest.mark.parametrize("command", ["check", "frames"])
def test_huge_curve_parameter(tmp_path, capsys, command):
    path = tmp_path / "c.json"
    path.write_text(f'{{"kind": "arctan", "vm_mL": {HUGE_TEXT}, "p0_mmHg": 90, "p1_mmHg": 50}}')
    err = _cli_error(["curve", command, str(path)], capsys)
    assert "c.json" in err and "'vm_mL'" in err and SHORT in err and "out of range" in err


@pytest.mark.parametrize("curve, field", [
    ({"kind": "points", "p_mmHg": [0, HUGE], "v_mL": [60, 70]}, "p_mmHg[1]"),
    ({"kind": "q9_6_table", "entries_q9_6": [HUGE] * 65}, "entries_q9_6"),
])
def test_huge_curve_list_entry(tmp_path, curve, field):
    from ref.setpoint_curves import load_curve_file

    path = tmp_path / "c.json"
    path.write_text(json.dumps(curve))
    with pytest.raises(KitError) as ei:
        load_curve_file(path)
    assert ei.value.file == str(path) and ei.value.field == field and ei.value.value == SHORT


def test_good_curve_still_loads(tmp_path):
    from ref.setpoint_curves import default_arctan, load_curve_file, save_curve_file

    path = tmp_path / "c.json"
    save_curve_file(default_arctan(), path)
    assert load_curve_file(path) == default_arctan()


# ---- 5: booleans where the format says 0 or 1 (and a huge integer cell)

def test_enabled_true_false_is_refused(tmp_path, capsys):
    path = _csv(tmp_path, enabled=("True", "False", "True"))
    err = _cli_error(["recording", "check", str(path)], capsys)
    assert "rec.csv" in err and "row 1" in err and "'enabled'" in err and "'True'" in err


def test_enabled_zero_one_still_passes(tmp_path):
    from ref.recording import read_recording

    rec = read_recording(_csv(tmp_path, enabled=("1", "0", "1.0")))
    assert rec.data["enabled"].tolist() == [1, 0, 1]


def test_boolean_enabled_column_in_parquet_is_refused(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ref.recording import PARQUET_META_KEY, read_recording

    df = read_recording(_csv(tmp_path)).data
    df["enabled"] = df["enabled"].astype(bool)
    table = pa.Table.from_pandas(df, preserve_index=False)
    table = table.replace_schema_metadata(
        {PARQUET_META_KEY: b'{"format": "compliance-recording/1", "sample_rate_hz": 512}'})
    out = tmp_path / "b.parquet"
    pq.write_table(table, out)
    with pytest.raises(KitError, match="boolean") as ei:
        read_recording(out)
    assert ei.value.file == str(out) and ei.value.field == "enabled" and ei.value.row == 1


@pytest.mark.parametrize("cell", [HUGE_TEXT, "-" + TOO_LONG_TEXT])
def test_huge_integer_cell(tmp_path, capsys, cell):
    path = _csv(tmp_path, p_fluid=cell)
    err = _cli_error(["recording", "check", str(path)], capsys)
    assert "rec.csv" in err and "row 1" in err and "'p_fluid_mmHg'" in err and "non-finite" in err
    assert cell[:20] + "..." in err and cell not in err


# ---- 6: calibration volumes that overflow the fit

def _cal(tmp_path: Path, rows: str) -> Path:
    path = tmp_path / "cal.csv"
    path.write_text("v_injected_mL,w_mm\n" + rows)
    return path


def test_calibration_volume_out_of_range(tmp_path, capsys):
    path = _cal(tmp_path, "0,-10\n1e308,0\n1.7e308,10\n")
    err = _cli_error(["membrane", "--calibrate", str(path), "--json"], capsys)
    assert "cal.csv" in err and "row 3" in err and "'v_injected_mL'" in err and "'1e308'" in err
    assert "out of range" in err


def test_calibration_deflections_that_determine_no_fit(tmp_path, capsys):
    path = _cal(tmp_path, "0,0\n1,5e-324\n2,1e-323\n")  # strictly rising, yet every row of the fit the same
    err = _cli_error(["membrane", "--calibrate", str(path), "--json"], capsys)
    assert "cal.csv" in err and "'w_mm'" in err and "not finite" in err


def test_calibration_good_file_still_gives_valid_json(tmp_path, capsys):
    from ref.membrane_calibration import example_path

    assert main(["membrane", "--calibrate", str(example_path()), "--json"]) == 0
    res = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"{c} in --json"))
    assert res["n_points"] == 14
