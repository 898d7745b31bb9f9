"""verify.synth_footprint: what a refit of the (estimate) parameters leaves of a planted effect."""

from __future__ import annotations

import json

import numpy as np
import pytest

from verify.synth import FAMILIES, REDRAW_FACTOR, synthesize
from verify.synth_footprint import footprint


@pytest.mark.parametrize("eff,absorbed", [
    # at one mean flow a laminar part of the orifice law is another orifice area, to first order
    ("orifice_law", True),
    # a polytropic index stiffens the air as a smaller air volume does
    ("gas_polytropic", True),
    # no (estimate) parameter puts a pressure proportional to the inflow at the fluid tap
    ("series_resistance", False),
    # compliance on the fluid side: the air-side parameters cannot store fluid
    ("trapped_air", False),
])
def test_the_footprint_is_what_a_recalibration_leaves(eff, absorbed):
    fp = footprint(eff, 11, 12.0, footprint_floor=False)  # sized by the imprint alone
    ratio = fp["footprint_rel_noise"] / fp["size_rel_noise"]
    assert 0.0 <= ratio <= 1.05  # the refit starts at the truth, so it only takes away
    assert (ratio < 0.15) if absorbed else (ratio > 0.4), ratio
    assert set(fp["refit_factors"]) == set(fp["true_factors"])


def test_no_effect_has_no_footprint():
    fp = footprint("none", 11, 6.0)
    assert fp["footprint_rel_noise"] == 0.0 and set(fp["footprint_rel_noise_by_channel"]) >= {"u_valve_mV"}


@pytest.mark.parametrize("eff", ["orifice_law", "air_leak", "valve_asymmetry", "gas_polytropic"])
def test_the_synth_enlarges_an_absorbed_effect_until_a_recalibration_leaves_half_its_size(eff):
    # The synth's floor is a chord refit (verify.synth.Refit); the full refit here checks it independently.
    fp = footprint(eff, 11, 12.0)
    t = synthesize(eff, 11, 12.0).truth
    assert t["footprint_enlarged"] and fp["size_rel_noise"] > t["target_size_rel_noise"]
    goal = t["target_size_rel_noise"] / REDRAW_FACTOR
    assert 0.6 * goal <= fp["footprint_rel_noise"] < 1.0  # what is left is there, and still below the noise
    # the synth's per-beat figure (its chord refit) is the full refit's, within what two refits differ by
    assert t["footprint_beat_rel_noise_refit"] == pytest.approx(fp["footprint_beat_rel_noise"], rel=0.5, abs=0.01)
    plain = synthesize(eff, 11, 12.0, footprint_floor=False).truth
    assert abs(plain["parameters"][FAMILIES[eff].param]) < abs(t["parameters"][FAMILIES[eff].param])


def test_the_per_beat_floor_enlarges_what_a_prediction_from_each_beat_start_cannot_see():
    # A laminar orifice part that the closed-loop floor leaves at half its size is mostly a slow drift, which
    # a prediction from each beat's start takes away (the per-beat footprint: tiny). The experiment's floor on
    # the per-beat footprint enlarges it several times more, until that is half the drawn size too.
    plain = synthesize("orifice_law", 11, 12.0).truth
    goal = plain["target_size_rel_noise"] / REDRAW_FACTOR
    assert plain["footprint_beat_rel_noise_refit"] < 0.3 * goal  # recorded, and not sized by
    beat = synthesize("orifice_law", 11, 12.0, per_beat_floor=True).truth
    assert beat["footprint_beat_rel_noise_refit"] >= 0.9 * goal
    assert beat["parameters"]["R_lin_Pa_s_per_m3"] > 3.0 * plain["parameters"]["R_lin_Pa_s_per_m3"]
    assert beat["footprint_rel_noise_refit"] > 1.0  # a closed-loop replay shows it: a slow drift above the noise


def test_an_effect_the_calibration_cannot_absorb_is_sized_as_before():
    a = synthesize("trapped_air", 11, 12.0)
    b = synthesize("trapped_air", 11, 12.0, footprint_floor=False)
    assert not a.truth["footprint_enlarged"] and a.recording.equals(b.recording)
    assert a.truth["footprint_rel_noise_refit"] >= a.truth["target_size_rel_noise"] / REDRAW_FACTOR


def test_missing_only_keeps_the_footprints_a_log_already_has(tmp_path):
    from verify.benchmarks.diagnose_chamber import read_log
    from verify.synth_footprint import add_footprints

    base = {"effect": "none", "named": "none", "correct": True, "size_rel_noise": 0.0, "param_ok": None,
            "duration_s": 6.0}
    log = tmp_path / "log.jsonl"
    log.write_text(json.dumps(dict(base, seed=3, footprint_rel_noise=0.123)) + "\n"
                   + json.dumps(dict(base, seed=4)) + "\n")
    add_footprints(str(log), str(tmp_path / "out.jsonl"), missing_only=True)
    rows = read_log(tmp_path / "out.jsonl")
    assert [r["seed"] for r in rows] == [3, 4]
    assert rows[0]["footprint_rel_noise"] == 0.123  # kept, though a no-effect record has none
    assert rows[1]["footprint_rel_noise"] == 0.0  # computed
    add_footprints(str(log), str(tmp_path / "all.jsonl"))
    assert read_log(tmp_path / "all.jsonl")[0]["footprint_rel_noise"] == 0.0  # recomputed without it


def test_beat_starts_are_where_the_pump_flow_leaves_zero():
    from verify.synth import beat_starts

    q = np.zeros(100)
    for a in (7, 40, 73):  # three systoles of 12 samples, exactly 0 between them
        q[a:a + 12] = np.sin(np.linspace(0.1, np.pi - 0.1, 12))
    assert beat_starts(q).tolist() == [7, 40, 73]
    assert beat_starts(np.ones(20)).size == 0  # a flow that never stops has no start in the record


def test_the_per_beat_footprint_takes_out_a_quadratic_per_beat_and_keeps_what_varies_within_it():
    from verify.synth import per_beat_rms

    rng = np.random.default_rng(1)
    starts = np.array([5, 205, 405, 605])
    x = np.full(700, 1e3)  # before the first start and after the last: no complete beat, not counted
    for a, b in zip(starts[:-1], starts[1:]):
        t = np.linspace(0.0, 1.0, b - a)
        x[a:b] = np.polyval(rng.normal(0.0, 10.0, 3), t)  # a level, a drift, a curvature: each its own per beat
    assert per_beat_rms(x, starts) < 1e-9
    amp = 0.3
    for a, b in zip(starts[:-1], starts[1:]):
        x[a:b] += amp * np.sin(2 * np.pi * 8 * np.linspace(0.0, 1.0, b - a, endpoint=False))
    assert per_beat_rms(x, starts) == pytest.approx(amp / np.sqrt(2), rel=0.02)  # 8 cycles a beat stay
    assert np.isnan(per_beat_rms(x, starts[:1]))  # one start: no complete beat
