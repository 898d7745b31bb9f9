"""The pump flow the chamber replay integrates: bench.md's half-sine fitted to the logged flow, beat by beat.

Why: the replay integrates the pump flow into the membrane volume, so the
flowmeter's white noise (0.2 L/min rms, bench.md) becomes a random walk of about
0.2 mL over a beat, and each beat's window starts from the measured state with
that walk ahead of it. The pump is an ideal flow source whose waveform bench.md
gives (``ref.pump``); fitted per beat (start, systole duration, amplitude) it keeps
the timing, stroke volume and shape of every beat the flowmeter saw, without its
noise.

The fit stands in for the logged flow only where the logged flow is that pump:
the residual must look like white noise. CHOICE: two tests, both on the fit's own
residual (no noise level is assumed):
- shape: the beat-averaged residual per phase bin, over its standard error from
  the beat-to-beat scatter, has a chi-square per bin of at most ``SHAPE_CHI2_MAX``
  (0.7-1.0 for a half-sine plus white noise; a stroke clipped at 80 % of its peak gives thousands). It is a
  significance test, so its power grows with the number of beats: it rejected one true half-sine of 73 beats
  at 2.03 (docs/synth.md, session 15). A floor on the size of shape error that matters is still to be set;
- beats: a beat whose residual rms is more than ``BEAT_RMS_MAX`` times the median
  beat's keeps its logged flow (an odd beat, a partial one at the record's end).
If the shape test fails, or fewer than half the beats pass, the logged flow is
replayed as it is, and ``PumpFit.reason`` says why.

Never: read the sidecar's pump settings, know the truth, or decide beats (the caller's onsets are used).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from verify.diagnose import signals

SHAPE_CHI2_MAX = 2.0
BEAT_RMS_MAX = 1.5
SHAPE_BINS = 40
LEAD_S = 0.1  # each beat's segment starts this long before its onset: the foot of the upstroke is in it


@dataclass
class PumpFit:
    q: np.ndarray  # the flow to replay, the logged one's unit and grid
    used: bool  # the fit replaces the logged flow (on the beats in ``fitted``)
    reason: str
    fitted: list[int] = field(default_factory=list)  # beats whose segment holds the fit
    beats: list[dict] = field(default_factory=list)  # per beat: t0_s, ts_s, amp, rms (fit), ok
    shape_chi2: float = float("nan")

    def summary(self) -> dict:
        return {"used": self.used, "reason": self.reason, "beats_fitted": len(self.fitted),
                "beats": len(self.beats), "shape_chi2_per_bin": self.shape_chi2}


def half_sine(t_s: np.ndarray, t0_s: float, ts_s: float, amp: float) -> np.ndarray:
    """``amp * sin(pi (t - t0)/ts)`` during ``[t0, t0 + ts)``, 0 elsewhere (ref.pump's beat)."""
    ph = t_s - t0_s
    on = (ph >= 0.0) & (ph < ts_s)
    return np.where(on, amp * np.sin(np.pi * np.clip(ph, 0.0, None) / max(ts_s, 1e-9)), 0.0)


def _fit_beat(t_s: np.ndarray, q: np.ndarray) -> np.ndarray | None:
    amp0 = float(np.max(q))
    above = t_s[q > 0.5 * amp0]
    if amp0 <= 0.0 or above.size < 3:
        return None
    ts0 = 1.5 * (above[-1] - above[0])  # a half-sine is above half its peak for 2/3 of its systole
    t00 = 0.5 * (above[0] + above[-1]) - 0.5 * ts0
    sol = least_squares(lambda x: half_sine(t_s, *x) - q, [t00, ts0, amp0],
                        x_scale=[1e-3, 1e-3, 1e-2 * amp0], xtol=1e-10, ftol=1e-10)
    return sol.x


def fit_pump(t_s: np.ndarray, q: np.ndarray, onsets: np.ndarray) -> PumpFit:
    """The half-sine per beat of the logged flow ``q`` (any unit) at the beat ``onsets`` (sample indices)."""
    t_s = np.asarray(t_s, dtype=float)
    q = np.asarray(q, dtype=float)
    onsets = np.asarray(onsets, dtype=int)
    if onsets.size < 2 or t_s.size != q.size:
        return PumpFit(q=q.copy(), used=False, reason="fewer than two beat onsets")
    dt = float(np.median(np.diff(t_s)))
    lead = int(round(LEAD_S / dt))
    model = q.copy()
    segs, beats = [], []
    for k in range(onsets.size):
        a = max(int(onsets[k]) - lead, 0)
        b = int(onsets[k + 1]) - lead if k + 1 < onsets.size else q.size
        x = _fit_beat(t_s[a:b], q[a:b]) if b - a > 8 else None
        if x is None:
            beats.append({"ok": False, "rms": float("nan")})
            segs.append((a, b, None, None))
            continue
        fit = half_sine(t_s[a:b], *x)
        r = q[a:b] - fit
        beats.append({"t0_s": float(x[0]), "ts_s": float(x[1]), "amp": float(x[2]),
                      "rms": float(np.sqrt(np.mean(r * r))), "ok": True})
        segs.append((a, b, fit, r))
    rms = np.array([bt["rms"] for bt in beats])
    med = float(np.nanmedian(rms)) if np.isfinite(rms).any() else float("nan")
    for bt in beats:
        bt["ok"] = bool(bt["ok"] and np.isfinite(med) and bt["rms"] <= BEAT_RMS_MAX * med)
    ok = [k for k, bt in enumerate(beats) if bt["ok"]]
    if len(ok) < max(2, (len(beats) + 1) // 2):
        return PumpFit(q=q.copy(), used=False, beats=beats,
                       reason=f"{len(ok)} of {len(beats)} beats fit a half-sine to within {BEAT_RMS_MAX:g} x the "
                              "median beat's residual")
    chi2 = _shape_chi2([(t_s[segs[k][0]:segs[k][1]] - beats[k]["t0_s"]) / beats[k]["ts_s"] for k in ok],
                       [segs[k][3] for k in ok])
    if not chi2 <= SHAPE_CHI2_MAX:
        return PumpFit(q=q.copy(), used=False, beats=beats, shape_chi2=chi2,
                       reason=f"the beat-averaged residual of the half-sine fit has a chi-square per bin of "
                              f"{chi2:.2f} (more than {SHAPE_CHI2_MAX:g}): the pump's stroke is not bench.md's "
                              "half-sine, so the logged flow is replayed")
    for k in ok:
        a, b, fit, _ = segs[k]
        model[a:b] = fit
    return PumpFit(q=model, used=True, fitted=ok, beats=beats, shape_chi2=chi2,
                   reason=f"{len(ok)} of {len(beats)} beats replayed from their fitted half-sine (beat-averaged "
                          f"residual chi-square per bin {chi2:.2f})")


def _shape_chi2(phases: list[np.ndarray], resids: list[np.ndarray]) -> float:
    """Chi-square per bin of the beat-averaged residual over the stroke and a little either side
    (phase -0.25 to 1.25 of the systole, where a wrong shape or timing shows): ``signals.phase_binned``
    on that span, bins that at least 3 beats reach."""
    span = [(np.asarray(ph) + 0.25) / 1.5 for ph in phases]  # the span onto phase_binned's [0, 1)
    keep = [(u >= 0.0) & (u < 1.0) for u in span]
    phase = np.concatenate([u[m] for u, m in zip(span, keep)])
    r = np.concatenate([np.asarray(x)[m] for x, m in zip(resids, keep)])
    beat = np.concatenate([np.full(int(m.sum()), i) for i, m in enumerate(keep)])
    m, se, n = signals.phase_binned(r, beat, phase, np.arange(len(span)), SHAPE_BINS)
    good = n >= 3
    if not good.any():
        return float("nan")
    if not np.all(se[good] > 0):
        return float("inf")  # no scatter at all (a noiseless record): nothing to denoise, and no test
    return float(np.mean((m[good] / se[good]) ** 2))
