"""`compliance golden verify|run|diff` with the model's engines (CLI end to end, temporary outputs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import require_tool
from verify.cli import main

ROOT = Path(__file__).resolve().parents[1]
VEC = ROOT / "golden" / "vectors"


def test_verify_committed_vectors_passes(capsys):
    assert main(["golden", "verify", "--vectors", str(VEC)]) == 0
    assert "vector sets equal" in capsys.readouterr().out


def test_verify_reports_a_tampered_vector(tmp_path, capsys):
    from golden.vectors import read_raw_records, write_vectors

    stim = VEC / "edge_tables.stim"
    (tmp_path / "edge_tables.stim").write_bytes(stim.read_bytes())
    n, raw = read_raw_records(VEC / "edge_tables.vec")
    pos = 0
    from golden.vectors import RECORD_FIXED

    for _ in range(700):
        pos += RECORD_FIXED + raw[pos + RECORD_FIXED - 1]
    b = bytearray(raw)
    b[pos] ^= 1  # dac low bit of tick 700
    write_vectors(tmp_path / "edge_tables.vec", n, bytes(b))
    assert main(["golden", "verify", "--vectors", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "tick 700, field 'dac'" in out and "adc_fluid" in out  # context: inputs and state before it


def test_verify_without_vectors_is_an_error(tmp_path):
    assert main(["golden", "verify", "--vectors", str(tmp_path)]) == 2


def test_run_engines_and_diff(tmp_path, capsys):
    require_tool("gcc")
    stim = str(VEC / "edge_adc.stim")
    fw, md, fl = tmp_path / "fw.vec", tmp_path / "model.vec", tmp_path / "float.npz"
    assert main(["golden", "run", "--engine", "firmware", "--stimulus", stim, "--out", str(fw)]) == 0
    assert main(["golden", "run", "--engine", "model", "--stimulus", stim, "--out", str(md)]) == 0
    assert main(["golden", "run", "--engine", "float", "--stimulus", stim, "--out", str(fl)]) == 0
    capsys.readouterr()
    assert main(["golden", "diff", str(fw), str(md)]) == 0
    assert "every field of every tick" in capsys.readouterr().out
    rc = main(["golden", "diff", str(fl), str(md)])
    out = capsys.readouterr().out
    assert "not for equality" in out and rc == 0, out
    with np.load(fl) as z:
        assert {"dac", "integ", "v_mL", "v_set_mL", "e_mL", "p_fluid_mmHg", "p_air_mmHg", "meta"} <= set(z.files)
        assert z["dac"].dtype == np.float64


def test_diff_of_results_of_different_stimuli_is_refused(tmp_path):
    a, b = tmp_path / "a.vec", tmp_path / "b.vec"
    assert main(["golden", "run", "--engine", "model", "--stimulus", str(VEC / "edge_adc.stim"), "--out", str(a)]) == 0
    assert main(["golden", "run", "--engine", "model", "--stimulus", str(VEC / "edge_tables.stim"), "--out", str(b)]) == 0
    assert main(["golden", "diff", str(a), str(b)]) == 2


@pytest.mark.parametrize("bad", [b"hello world", b""])
def test_diff_rejects_a_non_result(tmp_path, bad):
    p = tmp_path / "x.bin"
    p.write_bytes(bad)
    assert main(["golden", "diff", str(p), str(p)]) == 2
