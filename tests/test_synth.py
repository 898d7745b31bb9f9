"""verify.synth / `compliance synth`: deterministic, truth kept apart, effects concealed, bad names refused."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ref.recording import read_recording
from verify.cli import main
from verify.synth import EFFECTS, FAMILIES, NOT_YET, synthesize, write_synth

DUR = 6.0


def test_same_seed_gives_the_same_recording_and_another_seed_does_not():
    a = synthesize("none", 3, DUR).recording
    b = synthesize("none", 3, DUR).recording
    c = synthesize("none", 4, DUR).recording
    assert a.equals(b)
    assert not np.allclose(a["p_fluid_mmHg"].to_numpy(), c["p_fluid_mmHg"].to_numpy())


def test_truth_is_beside_the_recording_and_not_in_it(tmp_path):
    s = synthesize("series_resistance", 4, DUR)
    path = write_synth(s, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["recording.csv", "recording.json", "truth.json"]
    for f in ("recording.csv", "recording.json"):
        text = (tmp_path / f).read_text()
        assert "series_resistance" not in text and "R_s_Pa_s_per_m3" not in text
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["effect"] == "series_resistance" and truth["parameters"]["R_s_Pa_s_per_m3"] > 0
    rec = read_recording(path)
    assert len(rec.data) == int(DUR * 512)


def test_the_effect_is_below_the_noise_of_the_raw_recording():
    # Same seed: same operating point, parameters and noise; the difference of the two recordings is
    # the effect's imprint, measured here independently of synth's own sizing runs. Trapped air is a
    # family no (estimate) parameter mimics, so it is sized by its imprint (not enlarged).
    base = synthesize("none", 5, DUR)
    eff = synthesize("trapped_air", 5, DUR)
    assert not eff.truth["footprint_enlarged"]
    noise = base.truth["noise_rms"]
    for ch in ("p_fluid_mmHg", "p_air_mmHg", "w_mm"):
        d = eff.recording[ch].to_numpy() - base.recording[ch].to_numpy()
        assert np.sqrt(np.mean(d ** 2)) < noise[ch], ch
    d = eff.recording["p_fluid_mmHg"].to_numpy() - base.recording["p_fluid_mmHg"].to_numpy()
    assert np.sqrt(np.mean(d ** 2)) > 0.02 * noise["p_fluid_mmHg"]  # but it is there


def test_an_absorbed_effect_is_enlarged_but_a_recalibration_leaves_it_below_the_noise():
    # A 6 s air leak is mostly a bias the (estimate) parameters mimic: the synth enlarges it past the noise of
    # the raw recording, and the full refit (verify.synth_footprint, not the synth's chord refit) leaves
    # less than the noise of it, but not nothing.
    from verify.synth_footprint import footprint

    eff = synthesize("air_leak", 5, DUR)
    assert eff.truth["footprint_enlarged"] and eff.truth["size_rel_noise"] > 1.0
    fp = footprint("air_leak", 5, DUR)
    assert 0.05 < fp["footprint_rel_noise"] < 1.0


def test_unknown_effect_is_refused_with_the_valid_names(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["synth", "--effect", "bogus", "--seed", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bogus" in err and all(n in err for n in EFFECTS) and "not yet available" not in err
    assert not out.exists()


def test_families_are_exactly_the_ones_the_plant_implements():
    from ref.plant_params import RESERVED_SLOTS, check_aug

    assert not set(FAMILIES) & set(NOT_YET)
    assert NOT_YET == ()  # issue 6: all fifteen families of effects.md are implemented
    assert len(FAMILIES) == 15
    for f in FAMILIES.values():
        if f.slot >= 0:
            assert f.slot not in RESERVED_SLOTS
            a = np.zeros(32)
            a[f.slot] = f.trial
            check_aug(a)  # the plant accepts it


@pytest.mark.parametrize("fmt", ["parquet"])
def test_cli_writes_other_formats(tmp_path, fmt):
    assert main(["synth", "--effect", "none", "--seed", "2", "--out", str(tmp_path), "--format", fmt,
                 "--duration", str(DUR)]) == 0
    rec = read_recording(tmp_path / f"recording.{fmt}")
    assert rec.sidecar["format"] == "compliance-recording/1"
    assert json.loads((tmp_path / "truth.json").read_text())["effect"] == "none"


def test_without_logger_input_noise_only_the_inputs_change():
    noisy = synthesize("none", 7, DUR)
    clean = synthesize("none", 7, DUR, logger_input_noise=False)
    assert clean.truth["logger_input_noise"] is False and noisy.truth["logger_input_noise"] is True
    for ch in ("p_fluid_mmHg", "p_air_mmHg", "w_mm"):  # the plant, its sensor noise and the DAQ are the same
        np.testing.assert_array_equal(clean.recording[ch].to_numpy(), noisy.recording[ch].to_numpy())
    # the logger-only noise never feeds back into the loop, so the two differ by exactly that noise
    du = noisy.recording["u_valve_mV"].to_numpy() - clean.recording["u_valve_mV"].to_numpy()
    assert 1.8 < np.std(du) < 2.2 and abs(np.mean(du)) < 0.2  # the read-back's 2 mV rms
    dq = noisy.recording["q_in_Lmin"].to_numpy() - clean.recording["q_in_Lmin"].to_numpy()
    assert 0.15 < np.std(dq) < 0.25  # the flowmeter's 0.2 L/min rms, only in the noisy one


def test_an_operating_point_that_cannot_carry_the_effect_is_redrawn(monkeypatch):
    # supply_droop's imprint scales with the supply opening: on this seed's first operating point the
    # valve barely opens to supply, and even the largest plausible droop imprints a few % of its size.
    import verify.synth as synth

    s = synthesize("supply_droop", 3201, 20.0)
    t = s.truth
    assert t["operating_redraws"] >= 1
    assert t["target_size_rel_noise"] / 2 <= t["size_rel_noise"] <= 2 * t["target_size_rel_noise"]
    assert s.sidecar["pump"]["rate_bpm"] == t["operating"]["pump_rate_bpm"]  # the sidecar has the redrawn point
    monkeypatch.setattr(synth, "MAX_REDRAWS", 0)
    first = synthesize("supply_droop", 3201, 20.0).truth
    assert first["operating_redraws"] == 0 and first["size_rel_noise"] < first["target_size_rel_noise"] / 2
    assert first["operating"] != t["operating"]


def test_cli_says_what_a_recalibration_leaves_and_whether_the_effect_was_enlarged(tmp_path, capsys):
    assert main(["synth", "--effect", "orifice_law", "--seed", "2", "--out", str(tmp_path),
                 "--duration", str(DUR)]) == 0
    out = capsys.readouterr().out
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["footprint_enlarged"] and "enlarged" in out
    assert f"{truth['footprint_rel_noise_refit']:.2f} x noise left after a recalibration" in out
    assert f"({truth['footprint_beat_rel_noise_refit']:.2f} once a quadratic per beat is taken out)" in out


@pytest.mark.parametrize("effect,seed,options", [("air_leak", 3, {}), ("sensor_gain_offset", 4, {}),
                                                 ("channel_skew", 6, {}), ("none", 5, {}),
                                                 ("valve_asymmetry", 8, {"logger_input_noise": False})])
def test_a_truth_replays_to_its_recording_and_to_its_noiseless_twins(effect, seed, options):
    """replay_truth: the truth alone gives the synthesised recording back, bit for bit; without noise the
    channels differ from it by about the sensor noise; without the effect the twin differs only if there is one."""
    from verify.synth import replay_truth

    syn = synthesize(effect, seed, DUR, **options)
    assert syn.recording.equals(replay_truth(syn.truth))
    clean, clean_none = replay_truth(syn.truth, noise=False), replay_truth(syn.truth, noise=False, effect=False)
    for ch in ("p_fluid_mmHg", "p_air_mmHg", "w_mm"):
        sd = np.std(syn.recording[ch].to_numpy() - clean[ch].to_numpy())
        assert 0.6 < sd / syn.truth["noise_rms"][ch] < 1.6, ch
    moved = max(float(np.abs(clean[ch] - clean_none[ch]).max()) for ch in ("p_fluid_mmHg", "p_air_mmHg", "w_mm"))
    assert (moved > 0.0) is (effect != "none")
    assert clean["t_s"].equals(clean_none["t_s"]) and clean["q_in_Lmin"].equals(clean_none["q_in_Lmin"])


def test_a_pair_plants_two_effects_the_first_sized_as_it_is_alone():
    """synthesize_pair: the first effect takes synthesize's own draws (the same operating point, plant, noise and
    size when no redraw is needed), the second its own; both are planted, so the recording is the single
    effect's plus what the second adds, and the truth names both."""
    from verify.synth import replay_truth, synthesize_pair

    one = synthesize("series_resistance", 4, DUR)
    two = synthesize_pair("series_resistance", "sensor_gain_offset", 4, DUR)
    t = two.truth
    assert t["effects"] == ["series_resistance", "sensor_gain_offset"] and t["effect"] == "series_resistance+sensor_gain_offset"
    assert t["operating_redraws"] == one.truth["operating_redraws"] == 0 and t["operating"] == one.truth["operating"]
    first, second = t["planted"]
    assert first["parameters"] == one.truth["parameters"] and first["size_rel_noise"] == one.truth["size_rel_noise"]
    assert second["effect"] == "sensor_gain_offset" and second["parameters"]["gain"] != 0.0
    assert t["sized"] == [True, True] and 0.15 <= second["size_rel_noise"]
    ch = second["parameters"]["channel"]
    diff = two.recording[ch].to_numpy() - one.recording[ch].to_numpy()
    assert np.any(diff != 0.0)  # the gain is planted too
    assert replay_truth(t).equals(two.recording)  # the truth alone gives both effects back


@pytest.mark.parametrize("pair,field", [(("air_leak", "air_leak"), "air_leak, air_leak"), (("none", "air_leak"), "none"),
                                        (("air_leak", "bogus"), "bogus")])
def test_a_pair_of_the_same_effect_none_or_an_unknown_name_is_refused(pair, field):
    from ref.errors import KitError
    from verify.synth import synthesize_pair

    with pytest.raises(KitError) as exc:
        synthesize_pair(*pair, 1, DUR)
    assert exc.value.field == "--effect" and exc.value.value == field


def test_cli_plants_two_effects_and_refuses_three(tmp_path, capsys):
    out = tmp_path / "pair"
    assert main(["synth", "--effect", "series_resistance", "--effect", "sensor_gain_offset", "--seed", "4",
                 "--out", str(out), "--duration", str(DUR)]) == 0
    said = capsys.readouterr().out
    truth = json.loads((out / "truth.json").read_text())
    assert truth["effects"] == ["series_resistance", "sensor_gain_offset"]
    assert "effect series_resistance + sensor_gain_offset" in said
    for p in truth["planted"]:
        assert f"{p['effect']}: imprint {p['size_rel_noise']:.2f} x noise" in said
    bad = tmp_path / "three"
    assert main(["synth", "--effect", "air_leak", "--effect", "gas_polytropic", "--effect", "trapped_air",
                 "--out", str(bad), "--duration", str(DUR)]) == 2
    assert "at most two effects" in capsys.readouterr().err and not bad.exists()
