"""The committed excerpts of FDA MCL files the kit does not bundle, and the check that an excerpt stands in for
its whole file: the data are whole rows on the database's grid, the pressures as smooth as the bundled files'
(a mis-copied digit is a jump), the check refuses bad input before it diagnoses, and its committed run names
the files the kit holds."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ref.errors import KitError
from verify.benchmarks import fda_excerpts
from verify.diagnose import fda
from verify.diagnose.fda import EXCERPT_FILES, EXCERPT_S, excerpt_fda_dir, read_fda_csv
from verify.sections import s60_diagnosis_fda


def _second_difference_max(x: np.ndarray) -> float:
    return float(np.abs(np.diff(x, 2)).max())


@pytest.mark.parametrize("name", sorted(EXCERPT_FILES))
def test_excerpt_is_the_first_seconds_of_a_1khz_file(name):
    path = excerpt_fda_dir() / name
    rec = read_fda_csv(path)
    lines = path.read_text().splitlines()
    # every row is the database's: k ms, written without trailing zeros, none dropped or repeated
    t = np.array([float(ln.split(",")[0]) for ln in lines])
    np.testing.assert_array_equal(t, np.arange(t.size) / 1000.0)
    assert not any(tok.endswith("0") for tok in (ln.split(",")[0] for ln in lines) if "." in tok)
    assert t[-1] < EXCERPT_S and t.size == round(EXCERPT_S * 1000)
    assert rec.fs_hz == pytest.approx(1000.0)


@pytest.fixture(scope="module")
def bundled_limit() -> float:
    """The largest second difference of either pressure on the four bundled files."""
    bundled = fda.bundled_fda_dir()
    assert bundled is not None
    return max(_second_difference_max(getattr(read_fda_csv(bundled / f), ch))
               for f in fda.BUNDLED_FILES for ch in ("p_central_mmHg", "p_peripheral_mmHg"))


@pytest.mark.parametrize("name", sorted(EXCERPT_FILES))
def test_excerpt_pressures_are_as_smooth_as_the_bundled_files(name, bundled_limit):
    """The database low-passes its pressures at 55 Hz and writes 0.1 mmHg: on the four bundled files no
    second difference exceeds 0.3 mmHg. A copied value off by d moves one by 2d, so any error above 0.3 mmHg
    (a wrong units or tens digit, most wrong tenths) shows; the copy's real check is the second copy."""
    limit = bundled_limit
    assert limit <= 0.31
    rec = read_fda_csv(excerpt_fda_dir() / name)
    for ch in ("p_central_mmHg", "p_peripheral_mmHg"):
        assert _second_difference_max(getattr(rec, ch)) <= limit + 1e-9, ch
    assert 0.0 < rec.p_central_mmHg.min() and rec.p_central_mmHg.max() < 200.0
    assert -200.0 < rec.q_in_mLs.min() and rec.q_in_mLs.max() < 800.0


def test_head_keeps_the_first_seconds_only():
    path = excerpt_fda_dir() / sorted(EXCERPT_FILES)[0]
    rec = read_fda_csv(path)
    h = rec.head(5.0)
    assert len(h) == 5000 and h.t_s[-1] == pytest.approx(4.999)
    np.testing.assert_array_equal(h.p_central_mmHg, rec.p_central_mmHg[:5000])
    assert "first 5 s" in h.source and h.meta["excerpt_s"] == 5.0


def test_check_refuses_an_output_it_cannot_write_before_diagnosing(monkeypatch, capsys):
    monkeypatch.setattr(fda_excerpts, "_record", lambda rec: pytest.fail("diagnosed before the output was checked"))
    assert fda_excerpts.main(["/proc/nope/fda_excerpts.json"]) == 2
    assert "output" in capsys.readouterr().err


def test_check_names_a_missing_excerpt(monkeypatch, tmp_path):
    monkeypatch.setattr(fda, "excerpt_fda_dir", lambda: tmp_path)
    monkeypatch.setattr(fda_excerpts, "_record", lambda rec: pytest.fail("diagnosed with an excerpt missing"))
    with pytest.raises(KitError, match="excerpt missing") as exc:
        fda_excerpts.run(tmp_path / "out.json")
    assert str(tmp_path) in str(exc.value) and not (tmp_path / "out.json").exists()


def test_committed_run_covers_the_files_the_kit_holds():
    res = json.loads(s60_diagnosis_fda.EXCERPT_CHECK.read_text())
    assert res["excerpt_s"] == EXCERPT_S
    assert [r["file"] for r in res["bundled"]] == list(fda.BUNDLED_FILES)
    assert {r["file"]: r["database_path"] for r in res["excerpts"]} == EXCERPT_FILES
    assert res["agree"] == sum(r["whole"]["effects"] == r["excerpt"]["effects"] for r in res["bundled"])
    for r in res["bundled"]:
        assert r["whole"]["duration_s"] > 50.0 and r["excerpt"]["duration_s"] == pytest.approx(EXCERPT_S - 0.001)
    text = s60_diagnosis_fda._excerpt_check()
    assert f"on {res['agree']} of {len(res['bundled'])}" in text


def test_section_diagnoses_an_excerpt_even_without_the_bundled_files(tmp_path, monkeypatch):
    from verify.report import ReportContext

    monkeypatch.setattr(fda, "bundled_fda_dir", lambda: None)
    out = tmp_path / "report"
    out.mkdir()
    ctx = ReportContext(out_dir=out, quick=True)
    page = s60_diagnosis_fda.build(ctx)
    first = list(EXCERPT_FILES)[0]  # quick mode diagnoses the first
    assert "were not found" in page and "not bundled" in page
    assert first in page and "held-out rms before (mmHg)" in page
    assert ctx.figures == [f"fig_diag_fda_{first.split('_COres')[0]}.png"]


def test_section_says_when_the_excerpt_check_has_no_committed_run(tmp_path, monkeypatch):
    monkeypatch.setattr(s60_diagnosis_fda, "EXCERPT_CHECK", tmp_path / "none.json")
    assert "No committed run" in s60_diagnosis_fda._excerpt_check()
