"""verify.synth_beat_replay: the nominal plant replayed beat by beat from the true start states."""

from __future__ import annotations

import numpy as np
import pytest

from ref.closed_loop import T_W_TRUE, run_closed_loop
from ref.plant import X_W_mm
from ref.plant_params import N_AUG
from tests.bench_rows import bench_row
from verify import synth
from verify.synth_beat_replay import BeatReplay, beat_footprint


def _case(effect: str, seed: int, duration_s: float):
    s = synth.synthesize(effect, seed, duration_s, footprint_floor=False)
    t = s.truth
    op, f = t["operating"], t["perturbed"]["factors"]
    return s, op, f, synth._true_bench_of(synth.BENCH, op, f, True)


def test_the_loop_keeps_the_state_at_the_ticks_asked_and_runs_as_before():
    ticks = [1500, 40, 900]  # any order: the rows come back in the order asked
    plain = run_closed_loop(4.0, seed=3, settle_s=1.0, noise=False)
    cut = run_closed_loop(4.0, seed=3, settle_s=1.0, noise=False, capture_ticks=ticks)
    assert cut.captured.shape[0] == 3
    for row, k in zip(cut.captured, ticks):
        assert row[X_W_mm] == cut.tick_out[k, T_W_TRUE]  # the state at the tick's start, as the tick logs it
    # the run is the same to rounding (the integrator's scratch starts afresh at each piece)
    np.testing.assert_allclose(cut.log_out, plain.log_out, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="capture_ticks"):
        run_closed_loop(1.0, noise=False, capture_ticks=[500])


def test_the_nominal_replayed_from_its_own_states_is_its_own_run():
    # no effect and the true factors: the replay is the run itself, so nothing is left, and the refit moves nothing
    s, op, f, tb = _case("none", 21, 8.0)
    rep = BeatReplay(synth.BENCH, tb, op, f, 8.0, 21, np.zeros(N_AUG))
    assert rep.k_starts.size >= 5
    assert np.max(np.abs(rep.model(rep.f0) - rep.target)) < 1e-6
    fp = rep.footprint()
    assert fp["footprint"] < 1e-6 and fp["imprint"] < 1e-6


def test_a_planted_effect_leaves_a_beat_footprint_the_refit_only_reduces():
    s, *_ = _case("series_resistance", 22, 10.0)
    fp = beat_footprint(s.truth)
    # R_s Q_in at the fluid tap follows the inflow pulse within each beat: no restart removes it
    assert 0.02 < fp["footprint"] <= fp["imprint"] * 1.0001
    assert fp["by_channel"]["p_fluid_mmHg"] == fp["footprint"]
    assert set(fp["factors"]) == set(synth.PERTURB)


def test_the_beat_floor_enlarges_what_a_calibration_absorbs_per_beat_and_leaves_the_rest_bit_for_bit():
    # a laminar orifice part is another orifice area at one mean flow, beat by beat too
    plain = synth.synthesize("orifice_law", 11, 12.0)  # the benchmark's sizing
    floored = synth.synthesize("orifice_law", 11, 12.0, beat_floor=True)
    t = floored.truth
    goal = t["target_size_rel_noise"] / synth.REDRAW_FACTOR
    assert 0.9 * goal <= t["footprint_beat_replay_rel_noise"] <= 1.1 * goal
    assert beat_footprint(t)["footprint"] == t["footprint_beat_replay_rel_noise"]  # the truth replays to it
    r_plain, r_floor = (s.truth["parameters"]["R_lin_Pa_s_per_m3"] for s in (plain, floored))
    assert r_floor > 2.0 * r_plain and t["footprint_enlarged"]
    assert beat_footprint(plain.truth)["footprint"] < 0.9 * goal
    # an air leak's replay on the logged command is not masked by the loop: left as the default sizes it
    leak, leak_floored = (synth.synthesize("air_leak", 11, 12.0, beat_floor=b) for b in (False, True))
    assert leak_floored.truth["footprint_beat_replay_rel_noise"] > goal
    assert leak_floored.recording.equals(leak.recording)


def test_a_log_gets_each_recordings_beat_footprint_and_a_row_the_synth_no_longer_gives_is_an_error(tmp_path):
    import json

    from ref.errors import KitError
    from verify.synth_beat_replay import add_beat_footprints

    t = synth.synthesize("series_resistance", 23, 6.0).truth
    row = bench_row("series_resistance", 23, duration_s=6.0, truth_parameters=t["parameters"],
                    size_rel_noise=t["size_rel_noise"], operating_redraws=t["operating_redraws"],
                    footprint_enlarged=t["footprint_enlarged"])
    none = bench_row("none", 24, duration_s=6.0)
    log, out = tmp_path / "rows.jsonl", tmp_path / "out.jsonl"
    log.write_text(json.dumps(none) + "\n" + json.dumps(row) + "\n")
    done = add_beat_footprints(str(log), str(out))
    assert done[0] == none  # a record without an effect has nothing to replay
    assert done[1]["footprint_beat_replay_rel_noise"] == beat_footprint(t)["footprint"]
    assert [json.loads(x) for x in out.read_text().splitlines()] == done
    bad = dict(row, truth_parameters={"R_s_Pa_s_per_m3": 1.0})
    log.write_text(json.dumps(none) + "\n" + json.dumps(bad) + "\n")
    out.unlink()
    with pytest.raises(KitError, match=r"rows\.jsonl, row 2, field 'truth_parameters'"):
        add_beat_footprints(str(log), str(out))
    assert not out.exists()  # nothing written


def test_a_benchmark_case_carries_its_beat_footprint_beside_the_diagnosis(monkeypatch):
    from types import SimpleNamespace

    import verify.benchmarks.chamber_visible as visible
    import verify.diagnose.engine as engine
    from verify.benchmarks.diagnose_chamber import case_row
    from verify.diagnose.bench_cases import diagnose_synth

    # the diagnosis itself is not what is checked here: a stand-in answering none
    monkeypatch.setattr(engine, "diagnose", lambda rec, nominal: SimpleNamespace(
        effect="none", effects=[], parameters={"final": {}}, timing_s=0.0, ranking=[], unexplained=None))
    monkeypatch.setattr(visible, "visible_footprint", lambda syn: {})
    syn = synth.synthesize("series_resistance", 23, 6.0)
    row = case_row(diagnose_synth(syn, "series_resistance", 23))
    assert row["footprint_beat_replay_rel_noise"] == beat_footprint(syn.truth)["footprint"] > 0.0
    assert "footprint_beat_replay_rel_noise" not in syn.truth  # the synth's own truth is left as it was
    assert "footprint_beat_replay_rel_noise" not in case_row(diagnose_synth(synth.synthesize("none", 23, 6.0),
                                                                            "none", 23))
