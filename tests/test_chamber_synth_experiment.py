"""verify.benchmarks.chamber_synth_experiment: committed cases re-synthesised, rows reused only where the
recording is the committed one."""

from __future__ import annotations

import json
from types import SimpleNamespace

import verify.benchmarks.chamber_synth_experiment as exp
from tests.bench_rows import bench_row


def test_a_case_with_the_committed_recording_keeps_its_row_and_a_changed_one_is_diagnosed(tmp_path, monkeypatch):
    import verify.diagnose.bench_cases as bench_cases
    import verify.synth as synth

    committed = [bench_row("orifice_law", 1, "none", size_rel_noise=6.4, truth_parameters={"R_lin": 1e6}),
                 bench_row("air_leak", 2, truth_parameters={"C": 2.0})]
    seen = {}

    def fake_synth(eff, seed, dur, **options):
        seen[(eff, seed)] = (dur, options)
        par = {"R_lin": 3e7} if eff == "orifice_law" else {"C": 2.0}  # the option enlarges only the orifice
        size = 150.0 if eff == "orifice_law" else 0.5
        return SimpleNamespace(truth={"effect": eff, "parameters": par, "size_rel_noise": size, "duration_s": dur,
                                      "operating_redraws": 0, "footprint_enlarged": False,
                                      "footprint_rel_noise_refit": 4.0, "footprint_beat_rel_noise_refit": 0.3})

    def fake_diagnose(syn, eff, seed):
        return {"effect": eff, "seed": seed, "named": "orifice_law", "effects": ["orifice_law"], "timing_s": 1.0,
                "parameters": {"final": {}}, "ranking": None, "unexplained": [], "truth": syn.truth}

    monkeypatch.setattr(synth, "synthesize", fake_synth)
    monkeypatch.setattr(bench_cases, "diagnose_synth", fake_diagnose)
    log = tmp_path / "log.jsonl"
    rows = exp.run_experiment({"per_beat_floor": True}, committed, log, workers=1)
    assert seen == {("orifice_law", 1): (20.0, {"per_beat_floor": True}),
                    ("air_leak", 2): (20.0, {"per_beat_floor": True})}
    assert [r["reused"] for r in rows] == [False, True]
    assert rows[0]["named"] == "orifice_law" and rows[0]["truth_parameters"] == {"R_lin": 3e7}
    assert rows[1]["named"] == "air_leak" and rows[1]["footprint_beat_rel_noise_refit"] == 0.3
    assert {k: rows[1][k] for k in committed[1]} == committed[1]  # the committed row, figures added
    assert [json.loads(line)["seed"] for line in log.read_text().splitlines()] == [1, 2]
    # a resumed run takes what the log has and synthesises nothing again
    seen.clear()
    assert exp.run_experiment({"per_beat_floor": True}, committed, log, workers=1) == rows and not seen


def test_same_recording_needs_every_part_of_the_truth():
    row = bench_row("air_leak", 2, truth_parameters={"C": 2.0})
    truth = {"parameters": {"C": 2.0}, "size_rel_noise": 0.5, "operating_redraws": 0, "footprint_enlarged": False}
    assert exp.same_recording(truth, row)
    for change in ({"parameters": {"C": 2.0000001}}, {"size_rel_noise": 0.51}, {"operating_redraws": 1},
                   {"footprint_enlarged": True}):
        assert not exp.same_recording(dict(truth, **change), row), change


def test_a_bad_log_to_resume_is_an_error_naming_the_file_and_line(tmp_path):
    import pytest

    from ref.errors import KitError

    log = tmp_path / "log.jsonl"
    log.write_text('{"effect": "air_leak"\n')
    with pytest.raises(KitError) as e:
        exp.run_experiment({}, [bench_row("air_leak", 2, truth_parameters={"C": 2.0})], log, workers=1)
    assert str(log) in str(e.value) and "row 1" in str(e.value)
