"""verify.benchmarks.chamber_visible: what the diagnosis's own calibration leaves of a planted effect without
noise, and its place in the committed benchmark's rows."""

from __future__ import annotations

import copy
import json

import pytest

from ref.errors import KitError
from tests.bench_rows import bench_row
from verify.benchmarks import chamber_visible as cv
from verify.synth import synthesize

DUR = 20.0


@pytest.fixture(scope="module")
def leak():
    return synthesize("air_leak", 1201, DUR)


def test_an_effect_of_zero_leaves_exactly_nothing_and_no_effect_has_no_figure(leak):
    zero = copy.deepcopy(leak)
    zero.truth["parameters"] = {k: 0.0 for k in zero.truth["parameters"]}
    v = cv.visible_footprint(zero)
    assert set(v) == {"p_fluid_mmHg", "p_air_mmHg", "w_mm", "max", "locked", "locked_max"}
    assert v["max"] == 0.0 and v["locked_max"] == 0.0
    assert cv.visible_footprint(synthesize("none", 1201, DUR)) == {}
    assert cv.row_fields({}) == {"footprint_visible_rel_noise": None, "footprint_visible_by_channel": None,
                                 "footprint_visible_locked_rel_noise": None}


def test_the_visible_footprint_is_the_largest_channel_and_grows_with_the_effect(leak):
    """A leak the loop masks (imprint 0.3-0.7 x noise) is unmasked by the open-loop replay, which follows the
    logged command that compensates it; twice the leak leaves more, but not twice as much (1.45 x on this
    record: the calibration's valve and volume take up a larger part of a larger leak)."""
    v = cv.visible_footprint(leak)
    assert v["max"] == max(v[ch] for ch in cv.CHANNELS) > 0.0
    # the beat average of a remainder is no larger than the remainder, and a leak's is mostly phase-locked
    assert v["locked_max"] == max(v["locked"].values())
    assert all(0.3 * v[ch] < v["locked"][ch] <= 1.01 * v[ch] for ch in ("p_fluid_mmHg", "p_air_mmHg"))
    double = copy.deepcopy(leak)
    double.truth["parameters"] = {k: 2.0 * x for k, x in leak.truth["parameters"].items()}
    assert v["max"] > 0.5  # above half the noise, where the imprint is below it
    assert 1.2 < cv.visible_footprint(double)["max"] / v["max"] < 2.0


def test_a_case_the_synth_no_longer_makes_is_refused_naming_it(leak):
    row = bench_row("air_leak", 1201, duration_s=DUR, size_rel_noise=leak.truth["size_rel_noise"],
                    truth_parameters={"leak_C_m3_per_s_Pa": 1.0})
    with pytest.raises(KitError) as e:
        cv.visible_case(row)
    assert "air_leak 1201" in str(e.value) and "re-run the benchmark" in str(e.value)


def test_adding_the_figure_changes_nothing_else_and_a_bad_rows_file_exits_2(tmp_path, monkeypatch, capsys):
    rows = [bench_row("air_leak", 1), bench_row("orifice_law", 2, "none"), bench_row("none", 3)]
    path = tmp_path / "rows.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    def fake_case(r):
        v = 0.1 * r["seed"]
        return dict(r, **cv.row_fields({"p_fluid_mmHg": v, "p_air_mmHg": 0.0, "w_mm": 0.0, "max": v,
                                        "locked": {"p_fluid_mmHg": v / 2, "p_air_mmHg": 0.0, "w_mm": 0.0},
                                        "locked_max": v / 2}))

    monkeypatch.setattr(cv, "visible_case", fake_case)
    assert cv.main(["--rows", str(path), "--workers", "1"]) == 0
    new = [json.loads(line) for line in path.read_text().splitlines()]
    assert [r["footprint_visible_rel_noise"] for r in new] == [0.1, 0.2, None]
    for old, r in zip(rows, new):
        assert {k: r[k] for k in old} == old
    curves = json.loads(capsys.readouterr().out)
    assert [c["n"] for c in curves["chamber_detection_curve_visible"]] == [0, 0, 1, 1, 0]  # 0.1, 0.2: bottoms of bins
    assert [c["n"] for c in curves["chamber_detection_curve_visible_locked"]] == [0, 1, 1, 0, 0]  # 0.05, 0.1
    path.write_text('{"effect": "air_leak"\n')
    assert cv.main(["--rows", str(path), "--workers", "1"]) == 2
    assert str(path) in capsys.readouterr().err and path.read_text() == '{"effect": "air_leak"\n'
