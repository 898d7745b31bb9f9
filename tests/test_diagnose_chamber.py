"""The chamber nominal model and its families on synthetic bench recordings (verify.synth)."""

from __future__ import annotations

import numpy as np
import pytest

from ref.plant_params import (A_EXHAUST_C_REL, A_INERTANCE_Pa_s2_per_m3, A_SUPPLY_DROOP_REL, A_TRAPPED_AIR_m3,
                              A_VISCO_Pa_s_per_m3)
from ref.recording import Recording
from verify.cli import main
from verify.diagnose.base import augmentation_classes
from verify.diagnose.engine import Engine
from verify.diagnose.nominal._chamber_command import skew_check
from verify.diagnose.nominal.chamber import Chamber, tick_phase_s
from verify.diagnose.nominal.windkessel import Windkessel2
from verify.synth import synthesize, write_synth


def _prepared(syn):
    nom = Chamber()
    return nom, nom.prepare(Recording(syn.recording, syn.sidecar, "synth"))


def test_tick_phase_is_recovered_from_the_logged_command():
    # ref.closed_loop starts the logger 0.37 ms after a tick: ticks sit at 2 - 0.37 ms on the logger's clock.
    syn = synthesize("none", 8, 6.0)
    ph = tick_phase_s(syn.recording["t_s"].to_numpy(), syn.recording["u_valve_mV"].to_numpy(), 0.002)
    assert abs(ph - (0.002 - 0.37e-3)) <= 2e-5


def test_nominal_fit_of_a_no_effect_recording_is_at_the_noise_and_finds_the_parameters():
    syn = synthesize("none", 21, 15.0)
    nom, data = _prepared(syn)
    eng = Engine(nom, data, families=[])
    f = eng.fit([])
    # noise of a centred [1/4, 1/2, 1/4] average of white sensor noise: sqrt(3/8) of the bench figure
    k = np.sqrt(3.0 / 8.0)
    noise = syn.truth["noise_rms"]
    for ch in ("p_fluid_mmHg", "p_air_mmHg"):
        assert f.metrics["train_rms"][ch] < 1.5 * k * noise[ch], ch
    # w also integrates the flowmeter's 0.2 L/min white noise over each beat: a random walk of
    # 0.2/60e-3 mL/s * sqrt(t / 256 Hz) ~ 0.1 mL (~0.03 mm) by the end of a beat, ~0.015 mm rms over it
    assert f.metrics["train_rms"]["w_mm"] < np.hypot(k * noise["w_mm"], 0.02)
    v = syn.truth["perturbed"]["values"]
    assert abs(f.theta["v_air0_mL"] / v["v_air0_mL"] - 1) < 0.05
    assert abs(f.theta["orifice_area_in2"] / v["orifice_area_in2"] - 1) < 0.02
    assert abs(f.theta["deadband_hi_mV"] - v["deadband_hi_mV"]) < 10.0


def test_a_clearly_sized_effect_is_named_and_its_parameter_found():
    syn = synthesize("series_resistance", 11, 20.0, size_rel_noise=4.0)
    nom, data = _prepared(syn)
    fams = [c for c in augmentation_classes() if "plant_aug" in c.hooks
            and c.name in ("series_resistance", "sensor_gain_offset", "membrane_nonlinear_elasticity")]
    d = Engine(nom, data, families=fams).run()
    assert d.effect == "series_resistance"
    true = syn.truth["parameters"]["R_s_Pa_s_per_m3"]
    assert abs(d.parameters["final"]["series_resistance.R_s_Pa_s_per_m3"]["value"] / true - 1) < 0.2


@pytest.mark.parametrize("slots", [{}, {A_TRAPPED_AIR_m3: 5e-6, A_EXHAUST_C_REL: 0.2},
                                   {A_INERTANCE_Pa_s2_per_m3: 3e6, A_VISCO_Pa_s_per_m3: 2e5}])
def test_replay_at_mean_valve_openings_is_the_replay_of_every_spool_sub_point(slots):
    # Without supply_droop the replay passes each step's openings averaged over its spool sub-points
    # to one rhs; a droop of 1e-300 (no physical change) forces the rhs of every sub-point instead.
    syn = synthesize("none", 23, 8.0)
    nom, data = _prepared(syn)
    theta = {p.name: p.init for p in nom.parameters(data)}
    wins = nom.windows(data, range(data.beat_starts.size - 1))

    class WithSlots(Chamber):
        droop = 0.0

        def plant_vectors(self, theta, data, augmentations, ctx):
            prm, aug = super().plant_vectors(theta, data, augmentations, ctx)
            for k, v in slots.items():
                aug[k] = v
            aug[A_SUPPLY_DROOP_REL] = self.droop
            return prm, aug

    fast = WithSlots().predict(theta, data, [], wins)
    slow_nom = WithSlots()
    slow_nom.droop = 1e-300
    slow = slow_nom.predict(theta, data, [], wins)
    for ch in ("p_fluid_mmHg", "p_air_mmHg", "w_mm"):
        ok = np.isfinite(slow[ch])
        assert ok.sum() > 1000 and np.array_equal(ok, np.isfinite(fast[ch]))
        assert np.max(np.abs(fast[ch][ok] - slow[ch][ok])) < 1e-9 * np.max(np.abs(slow[ch][ok])), ch


def test_chamber_families_apply_only_to_the_chamber_and_lumped_ones_not_to_it():
    ch, wk = Chamber(), Windkessel2()
    for cls in augmentation_classes():
        chamber_family = "plant_aug" in cls.hooks
        assert bool(cls.variants(ch)) == chamber_family, cls.__name__
        if chamber_family:
            assert not cls.variants(wk), cls.__name__


def test_bench_recording_refuses_the_windkessel_nominal(tmp_path):
    path = write_synth(synthesize("none", 1, 6.0), tmp_path / "rec")
    assert main(["diagnose", str(path), "--out", str(tmp_path / "d"), "--nominal", "windkessel2"]) == 2


def test_replay_floor_scores_the_calibration_against_the_truth_it_never_saw():
    from verify.diagnose.replay_floor import null_floor, truth_theta

    row = null_floor(5001, 20.0)
    truth = truth_theta(synthesize("none", 5001, 20.0).truth)
    assert set(row["fit_over_truth"]) == set(truth)
    for k in ("fitted", "truth", "fitted_clean_inputs", "truth_clean_inputs"):
        assert np.isfinite(row[k]) and row[k] > 0.0, k
    # the calibration identifies the dead band and the orifice to within 1 % on 20 s, clean inputs or not
    for tag in ("", "_clean_inputs"):
        for k in ("deadband_lo_mV", "deadband_hi_mV", "orifice_area_in2"):
            assert abs(row[f"fit_over_truth{tag}"][k] - 1.0) < 0.01, (tag, k)


def test_a_calibration_error_is_not_unexplained_structure_once_profiled():
    """At the synthesis's true parameters but valve C 2 % off, the held-out beats show structure far
    above the noise (the held-out set point resolves C); profiled over the calibration's parameters
    it is back at the noise floor, as at the truth itself."""
    from verify.diagnose.replay_floor import truth_theta

    syn = synthesize("none", 5001, 30.0)
    nom, data = _prepared(syn)
    eng = Engine(nom, data, families=[])
    fitted = eng.fit([])
    truth = truth_theta(syn.truth)
    at_truth = eng.evaluate(truth, [], like=fitted)
    off = eng.evaluate(dict(truth, valve_C_m3_per_s_Pa=0.98 * truth["valve_C_m3_per_s_Pa"]), [], like=fitted)
    worst = ("p_fluid_mmHg", "p_air_mmHg")
    assert max(off.metrics["chi2_heldout"][c] for c in worst) > 3.0 * max(at_truth.metrics["chi2_heldout"][c]
                                                                          for c in worst)
    prof_off, prof_truth = eng.profiled_chi2(off), eng.profiled_chi2(at_truth)
    for c in worst:
        assert prof_off[c] < 2.0 and prof_truth[c] < 2.0, (c, prof_off, prof_truth)
        assert prof_off[c] < 0.5 * off.metrics["chi2_heldout"][c]


@pytest.mark.parametrize("seed,channel", [(3, "p_fluid_mmHg"), (5, "w_mm")])
def test_the_logged_command_tells_a_channel_skew_from_a_sensor_lag(seed, channel):
    # verify.synth plants a skew or a lag of about the same size on the same channel for the same seed; a lag
    # of tau and a skew of -tau predict the same logged channel, but only the skew hides it from the controller
    slot = {"p_fluid_mmHg": 0, "w_mm": 1}[channel]
    verdicts = {}
    for effect in ("channel_skew", "sensor_lag"):
        syn = synthesize(effect, seed, 20.0)
        par = syn.truth["parameters"]
        assert par["channel"] == channel
        skew = par["skew_s"] if effect == "channel_skew" else -par["tau_s"]
        nom, data = _prepared(syn)
        wins = nom.windows(data, range(len(data.beat_starts) - 1))
        cand = [0.0, 0.0]
        cand[slot] = skew
        raw, phase = nom.command_inputs(data)
        spans = nom.spans_s(data, wins)
        chk = skew_check(raw, phase, (0.0, 0.0), tuple(cand), spans)
        verdicts[effect] = chk.verdict
        # (the share is not exact: 0.8-1.3 for true skews on these and the benchmark's records, the
        # interpolation and smoothing of the logged channels)
        if effect == "channel_skew":  # the command holds the signature of the skew the controller missed
            assert abs(chk.beta - 1.0) < 0.35, chk
        else:  # and none of it when the controller read the same lagged sensor
            assert abs(chk.beta) < 0.35, chk
        # the same check the other way round (the skew as base, none as candidate) gives the opposite verdict
        back = skew_check(raw, phase, tuple(cand), (0.0, 0.0), spans)
        assert back.verdict == {"supported": "contradicted", "contradicted": "supported"}[chk.verdict], back
        assert skew_check(raw, phase, tuple(cand), tuple(cand), spans) is None
    assert verdicts == {"channel_skew": "supported", "sensor_lag": "contradicted"}


def test_the_beats_around_a_set_point_change_are_replayed_like_the_others(monkeypatch):
    from verify.diagnose.nominal import chamber

    syn = synthesize("none", 21, 15.0)
    nom, data = _prepared(syn)
    t_beat = data.t_s[data.beat_starts]
    around = set()
    for c in syn.truth["operating"]["setpoint_changes"]:
        k = int(np.searchsorted(t_beat, c["t_s"], side="right")) - 1
        around |= {k, k + 1}
    assert around and data.meta["skipped_beats"] == [0]  # only the first beat, which has no command history
    f = Engine(nom, data, families=[]).fit([])
    for ch in ("p_fluid_mmHg", "p_air_mmHg", "w_mm"):
        rms = {k: float(np.sqrt(np.mean(f.resid[ch][a:b] ** 2)))
               for k, (a, b) in enumerate(zip(data.beat_starts[:-1], data.beat_starts[1:])) if k}
        others = max(v for k, v in rms.items() if k not in around)
        assert max(rms[k] for k in around if k in rms) < 1.5 * others, ch
    monkeypatch.setattr(chamber, "SKIP_SETPOINT_BEATS", True)  # the windows before session 16
    old = nom.prepare(Recording(syn.recording, syn.sidecar, "synth"))
    assert set(old.meta["skipped_beats"]) == {0} | {k for k in around if k < old.beat_starts.size - 1}
