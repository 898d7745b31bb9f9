"""verify.benchmarks.chamber_pump_input: the committed cases with the fitted pump flow, paired with their rows."""

from __future__ import annotations

import pytest

import verify.benchmarks.chamber_pump_input as exp
from ref.errors import KitError
from tests.bench_rows import bench_row


def test_paired_scores_both_runs_on_the_same_cases_and_lists_what_changed():
    committed = [bench_row("gas_polytropic", 1, "none"), bench_row("air_leak", 2), bench_row("none", 3),
                 bench_row("orifice_law", 4, "none")]
    rows = [bench_row("gas_polytropic", 1, pump_input={"used": True}),
            bench_row("air_leak", 2, param_ok=False, pump_input={"used": True}),
            bench_row("none", 3, pump_input={"used": False})]  # case 4 not run yet
    p = exp.paired(committed, rows)
    assert p["cases"] == 3 and p["pump_fit_used"] == 2
    assert p["logged_flow"]["chamber_family_accuracy"] == pytest.approx(0.5)
    assert p["fitted_pump"]["chamber_family_accuracy"] == pytest.approx(1.0)
    assert p["changed"] == [{"effect": "gas_polytropic", "seed": 1, "logged_flow": "none",
                             "fitted_pump": "gas_polytropic"}]
    assert p["param_changed"] == [{"effect": "air_leak", "seed": 2, "logged_flow": True, "fitted_pump": False}]


def test_a_case_whose_recording_is_not_the_committed_one_is_an_error(monkeypatch):
    from types import SimpleNamespace

    import verify.synth as synth

    monkeypatch.setattr(synth, "synthesize", lambda eff, seed, dur: SimpleNamespace(
        truth={"parameters": {}, "size_rel_noise": 0.9, "operating_redraws": 0, "footprint_enlarged": False}))
    with pytest.raises(KitError, match="does not synthesise the committed recording"):
        exp.pump_case(bench_row("air_leak", 5, size_rel_noise=0.5))


def test_a_bad_worker_count_is_refused(capsys):
    assert exp.main(["out.jsonl", "--workers", "0"]) == 2
    assert "--workers must be at least 1, got 0" in capsys.readouterr().err


def test_a_case_turns_the_fitted_flow_on_for_itself_only(monkeypatch):
    import verify.benchmarks.diagnose_chamber as dc
    import verify.diagnose.bench_cases as bench_cases
    import verify.synth as synth
    from verify.diagnose.nominal import chamber

    real = synth.synthesize("none", 100, 15.0)
    monkeypatch.setattr(synth, "synthesize", lambda eff, seed, dur: real)
    seen = []

    def fake_diagnose(syn, eff, seed):
        seen.append(chamber.PUMP_WAVEFORM)
        return {"named": "none"}

    monkeypatch.setattr(bench_cases, "diagnose_synth", fake_diagnose)
    monkeypatch.setattr(dc, "case_row", lambda r: dict(r))
    row = bench_row("none", 100, size_rel_noise=real.truth["size_rel_noise"],
                    truth_parameters=real.truth.get("parameters"))
    out = exp.pump_case(row)
    assert seen == [True] and chamber.PUMP_WAVEFORM is False
    assert out["pump_input"]["used"] and out["named"] == "none"
