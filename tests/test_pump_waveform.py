"""verify.diagnose.pump_waveform: bench.md's half-sine fitted to a logged pump flow, used only where the
residual is white noise."""

from __future__ import annotations

import numpy as np
import pytest

from verify.diagnose import pump_waveform as pw

FS = 512.0
NOISE = 0.2  # L/min, bench.md's flowmeter


def _beats(n: int = 24, seed: int = 3):
    """A pump flow in L/min: n beats of varying rate, systole and stroke, and the beats' true parameters."""
    rng = np.random.default_rng(seed)
    periods = rng.uniform(0.85, 1.2, n)
    t_end = float(periods.sum()) + 0.5
    t = np.arange(0.0, t_end, 1.0 / FS)
    q = np.zeros_like(t)
    truth, t0 = [], 0.3
    for per in periods:
        ts, amp = rng.uniform(0.28, 0.36) * per, rng.uniform(14.0, 22.0)
        q += pw.half_sine(t, t0, ts, amp)
        truth.append((t0, ts, amp))
        t0 += per
    return t, q, truth


def _onsets(t, truth):
    """The true beat starts' samples, less a few: the caller's beats are the foot of each upstroke."""
    return np.array([int(t0 * FS) - 3 for t0, _, _ in truth])


def _fit(t, q, truth):
    return pw.fit_pump(t, q, _onsets(t, truth))


def test_a_noisy_half_sine_is_replayed_from_its_fit_with_each_stroke_kept():
    t, clean, truth = _beats()
    logged = clean + np.random.default_rng(7).normal(0.0, NOISE, t.size)
    f = _fit(t, logged, truth)
    assert f.used and len(f.fitted) == len(truth) and f.shape_chi2 <= pw.SHAPE_CHI2_MAX
    # the fit takes out the noise: what is left of it is a small part of the flowmeter's (before the first
    # beat's segment the logged flow is kept)
    a = _onsets(t, truth)[0] - int(round(pw.LEAD_S * FS))
    assert np.array_equal(f.q[:a], logged[:a])
    assert np.sqrt(np.mean((f.q[a:] - clean[a:]) ** 2)) < 0.1 * NOISE
    for b, (t0, ts, amp) in zip(f.beats, truth):
        assert b["t0_s"] == pytest.approx(t0, abs=2e-3) and b["ts_s"] == pytest.approx(ts, abs=3e-3)
        # the stroke volume (2 amp ts / pi) within 0.5 %
        assert b["amp"] * b["ts_s"] == pytest.approx(amp * ts, rel=5e-3)


def test_a_flat_topped_stroke_is_not_bench_mds_pump_and_keeps_the_logged_flow():
    t, clean, truth = _beats()
    logged = np.minimum(clean, 12.0) + np.random.default_rng(8).normal(0.0, NOISE, t.size)
    f = _fit(t, logged, truth)
    assert not f.used and f.shape_chi2 > pw.SHAPE_CHI2_MAX
    assert "not bench.md's half-sine" in f.reason
    assert np.array_equal(f.q, logged)


def test_an_odd_beat_keeps_its_logged_flow_and_the_others_are_fitted():
    t, clean, truth = _beats()
    logged = clean + np.random.default_rng(9).normal(0.0, NOISE, t.size)
    onsets = _onsets(t, truth)
    k = 10
    a, b = onsets[k], onsets[k + 1]
    logged[a + 40:a + 140] += np.random.default_rng(10).normal(0.0, 6 * NOISE, 100)  # a burst in one beat
    f = pw.fit_pump(t, logged, onsets)
    assert f.used and k not in f.fitted and len(f.fitted) == len(truth) - 1
    lead = int(round(pw.LEAD_S * FS))
    assert np.array_equal(f.q[a - lead:b - lead], logged[a - lead:b - lead])
    assert np.sqrt(np.mean((f.q[onsets[k + 2]:] - clean[onsets[k + 2]:]) ** 2)) < 0.1 * NOISE


def test_a_flow_with_fewer_than_two_beats_is_left_as_it_is():
    t = np.arange(0.0, 1.0, 1.0 / FS)
    q = pw.half_sine(t, 0.2, 0.3, 18.0)
    f = pw.fit_pump(t, q, np.array([int(0.2 * FS)]))
    assert not f.used and np.array_equal(f.q, q) and "two beat onsets" in f.reason


def test_the_chamber_replays_the_fitted_flow_only_when_asked(monkeypatch):
    from ref.recording import Recording
    from verify.diagnose.nominal import chamber
    from verify.synth import synthesize

    syn = synthesize("none", 100, 15.0)
    rec = Recording(syn.recording, syn.sidecar, "synth-none-100")
    off = chamber.Chamber().prepare(rec)
    assert "pump_input" not in off.meta
    logged = chamber._centred(syn.recording["q_in_Lmin"].to_numpy(float) * (1000.0 / 60.0))[:off.n]
    assert np.array_equal(off.inputs[chamber.Q], logged)
    monkeypatch.setattr(chamber, "PUMP_WAVEFORM", True)
    on = chamber.Chamber().prepare(rec)
    assert on.meta["pump_input"]["used"]
    # the synth's flowmeter noise (0.2 L/min = 3.3 mL/s, x0.61 after the model grid's average) is what changes
    d = on.inputs[chamber.Q] - logged
    assert 1.6 < float(np.std(d)) < 2.5
    assert np.allclose(on.aux["q_m3s"] * 1e6, on.inputs[chamber.Q], rtol=1e-12)  # the replay's input too
