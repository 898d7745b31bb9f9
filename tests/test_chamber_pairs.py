"""verify.benchmarks.chamber_pairs: its cases, its scoring of a two-effect diagnosis, its log."""

from __future__ import annotations

import json

import pytest

from verify.benchmarks import chamber_pairs as cp


def _truth(a: str, b: str, seed: int = 70001) -> dict:
    planted = [{"effect": a, "parameters": {"R_s_Pa_s_per_m3": 4e5}, "size_rel_noise": 0.5},
               {"effect": b, "parameters": {"channel": "w_mm", "gain": 0.02, "offset": 0.0}, "size_rel_noise": 0.6}]
    return {"seed": seed, "effects": [a, b], "planted": planted, "sized": [True, True]}


def test_cases_are_two_different_families_on_seeds_no_other_run_uses():
    from verify.benchmarks.chamber_replicate import seeds_in_use
    from verify.diagnose.calibrate_chamber import LATER_SEED0
    from verify.synth import FAMILIES

    cases = cp.pair_cases(40)
    assert cases == cp.pair_cases(40) and cases[:12] == cp.pair_cases(12)
    assert all(a != b and a in FAMILIES and b in FAMILIES for a, b, _ in cases)
    assert len({(a, b) for a, b, _ in cases}) > 30  # drawn, not a fixed few
    seeds = {s for *_, s in cases}
    assert seeds == set(range(cp.PAIR_SEED0, cp.PAIR_SEED0 + 40))
    assert set(range(LATER_SEED0, LATER_SEED0 + 100)) <= seeds_in_use(-1)  # a replicate keeps off them too
    assert not seeds & seeds_in_use(-1)


def test_a_row_scores_both_named_the_first_name_and_false_names():
    final = {"series_resistance.R_s_Pa_s_per_m3": {"value": 4.5e5}, "sensor_gain_offset[w_mm].gain": {"value": 0.03}}
    both = cp.pair_row(_truth("series_resistance", "sensor_gain_offset"), "sensor_gain_offset",
                       ["sensor_gain_offset", "series_resistance", "unexplained"], final, [], 40.0, 60.0)
    assert both["both_named"] and both["first_planted"] and both["false_names"] == []
    assert [p["named"] for p in both["per_effect"]] == [True, True]
    assert [p["param_ok"] for p in both["per_effect"]] == [True, False]  # +12.5 % and +50 %
    one = cp.pair_row(_truth("series_resistance", "sensor_gain_offset"), "channel_skew",
                      ["channel_skew", "series_resistance"], final, [], 40.0, 60.0)
    assert not one["both_named"] and not one["first_planted"] and one["false_names"] == ["channel_skew"]
    assert [p["param_ok"] for p in one["per_effect"]] == [True, None]
    s = cp.score([both, one])
    assert s["chamber_pairs_both_named"]["k"] == 1 and s["chamber_pairs_both_named"]["n"] == 2
    assert s["chamber_pairs_effects_named"]["fraction"] == pytest.approx(0.75)
    assert s["chamber_pairs_with_false_name"]["k"] == 1 and s["chamber_pairs_first_planted"]["k"] == 1
    assert s["chamber_pairs_param_within_20pct"] == {"k": 2, "n": 3, "fraction": pytest.approx(2 / 3),
                                                     "ci95": s["chamber_pairs_param_within_20pct"]["ci95"]}


def test_a_bad_log_line_is_an_error_naming_the_file_and_line(tmp_path, capsys):
    row = cp.pair_row(_truth("series_resistance", "sensor_gain_offset"), "none", [], {}, [], 1.0, 60.0)
    log = tmp_path / "pairs.jsonl"
    log.write_text(json.dumps(row) + "\n" + json.dumps({"seed": 3}) + "\n")
    assert cp.main(["--score", str(log)]) == 2
    err = capsys.readouterr().err
    assert str(log) in err and "row 2" in err and "'planted'" in err
    log.write_text(json.dumps(row) + "\n")
    assert cp.main(["--score", str(log)]) == 0
    assert json.loads(capsys.readouterr().out)["chamber_pairs_cases"] == 1
    assert cp.main([]) == 2 and "give OUT" in capsys.readouterr().err


def test_a_run_given_a_log_that_holds_its_cases_resumes_it_without_diagnosing(tmp_path, monkeypatch):
    cases = cp.pair_cases(2)
    rows = [cp.pair_row(_truth(a, b, s), a, [a], {}, [], 1.0, 60.0) for a, b, s in cases]
    log = tmp_path / "pairs.jsonl"
    log.write_text("".join(json.dumps(r) + "\n" for r in reversed(rows)))
    monkeypatch.setattr(cp, "diagnose_pair", lambda *a: pytest.fail("a logged case was diagnosed again"))
    got = cp.run_logged(cases, 60.0, str(log), workers=2)
    assert [r["seed"] for r in got] == [s for *_, s in cases]  # in case order, whatever the log's
    assert log.read_text().count("\n") == 2  # nothing appended
