"""Locate a residual: where it concentrates in time, phase, regime and frequency, and how white it is.

Numbers first, then sentences built from them. Never: fit anything or decide
which family is present (that is the engine's job).
"""

from __future__ import annotations

import numpy as np

from verify.diagnose import signals
from verify.diagnose.base import Prepared

NBINS = 50
BANDS_HZ = ((0.0, 1.0), (1.0, 3.0), (3.0, 10.0), (10.0, 20.0), (20.0, 55.0), (55.0, np.inf))


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.std(a[ok]) == 0 or np.std(b[ok]) == 0:
        return 0.0
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def _phase_words(lo: float, hi: float, systole_end: float) -> str:
    part = "systole" if hi <= systole_end + 0.02 else "diastole" if lo >= systole_end - 0.02 else \
        "systole into diastole"
    return f"phase {lo:.2f}-{hi:.2f} of the beat ({part})"


def locate_channel(data: Prepared, ch: str, r: np.ndarray, beats_all: np.ndarray, beats_held: np.ndarray,
                   train_mask: np.ndarray, held_mask: np.ndarray) -> dict:
    """Where the residual `r` of output channel `ch` lives, in numbers and words."""
    fs = data.fs_hz
    beat, phase = signals.phase_of(data.n, data.beat_starts)
    ok = np.isfinite(r)
    rt, rh = r[train_mask & ok], r[held_mask & ok]
    out: dict = {"channel": ch, "rms_train": float(np.sqrt(np.mean(rt ** 2))),
                 "rms_heldout": float(np.sqrt(np.mean(rh ** 2))), "noise_sd_estimate": data.noise_sd.get(ch)}
    words: list[str] = []

    # --- phase within the beat (beat-averaged over all beats)
    m, se, _ = signals.phase_binned(r, beat, phase, beats_all, NBINS)
    q = data.regime.get("q_in_mLs")
    centers = (np.arange(NBINS) + 0.5) / NBINS
    syst_end = 0.35
    if q is not None:
        qm, _, _ = signals.phase_binned(q, beat, phase, beats_all, NBINS)
        above = np.flatnonzero(qm > 0.1 * np.nanmax(qm))
        syst_end = float((above[-1] + 1) / NBINS) if above.size else 0.35
    energy = np.nan_to_num(m) ** 2
    tot = float(energy.sum()) or 1.0
    k = int(np.nanargmax(np.abs(m)))
    strong = np.abs(np.nan_to_num(m)) >= 0.5 * abs(m[k])
    run = next((a, b) for a, b in signals.contiguous_runs(strong) if a <= k < b)
    out["phase"] = {
        "beat_averaged_rms": float(np.sqrt(np.nanmean(m ** 2))),
        "peak_phase": float(centers[k]), "peak_value": float(m[k]),
        "peak_interval": [float(run[0] / NBINS), float(run[1] / NBINS)],
        "systole_end_phase": syst_end,
        "energy_fraction_systole": float(energy[centers < syst_end].sum() / tot),
        "systole_fraction_of_beat": syst_end,
        "z_max": float(np.nanmax(np.abs(m / np.where(se > 0, se, np.nan)))),
    }
    words.append(f"The beat-averaged residual peaks at {m[k]:+.3g} {_unit(ch)} in "
                 f"{_phase_words(run[0] / NBINS, run[1] / NBINS, syst_end)}; "
                 f"{100 * out['phase']['energy_fraction_systole']:.0f} % of its energy falls in systole, "
                 f"which is {100 * syst_end:.0f} % of the beat.")

    # --- in phase with what (beat-averaged shapes)
    shapes = {}
    for name, x in (("inflow", data.regime.get("q_in_mLs")), ("inflow derivative", data.regime.get("dq_dt_mLs2")),
                    ("pressure", data.outputs.get(ch)),
                    ("pressure derivative", np.gradient(data.outputs[ch], 1 / fs) if ch in data.outputs else None)):
        if x is None:
            continue
        xm, _, _ = signals.phase_binned(x, beat, phase, beats_all, NBINS)
        shapes[name] = _corr(m, xm)
    out["in_phase_with"] = shapes
    if shapes:
        best = max(shapes, key=lambda s: abs(shapes[s]))
        words.append(f"Its beat shape correlates best with the {best} (r = {shapes[best]:+.2f}; "
                     + ", ".join(f"{n} {v:+.2f}" for n, v in shapes.items() if n != best) + ").")

    # --- time: beats
    nb = len(data.beat_starts) - 1
    per_beat = np.array([np.sqrt(np.nanmean(r[data.beat_starts[i]:data.beat_starts[i + 1]] ** 2))
                         if np.isfinite(r[data.beat_starts[i]:data.beat_starts[i + 1]]).any() else np.nan
                         for i in range(nb)])
    okb = np.isfinite(per_beat)
    trend = _corr(np.arange(nb)[okb].astype(float), per_beat[okb])
    worst = np.argsort(np.where(okb, per_beat, -1))[::-1][:3]
    out["time"] = {"per_beat_rms": [None if not np.isfinite(v) else float(v) for v in per_beat],
                   "worst_beats": [int(i) for i in worst],
                   "worst_beat_times_s": [float(data.t_s[data.beat_starts[i]]) for i in worst],
                   "max_over_median": float(np.nanmax(per_beat) / np.nanmedian(per_beat)),
                   "trend_corr_with_beat_number": trend,
                   "heldout_over_train_rms": out["rms_heldout"] / out["rms_train"] if out["rms_train"] else None}
    spread = "evenly over the beats" if out["time"]["max_over_median"] < 1.5 else \
        f"unevenly (the worst beat, at {out['time']['worst_beat_times_s'][0]:.1f} s, has " \
        f"{out['time']['max_over_median']:.1f} x the median beat's rms)"
    words.append(f"In time it is spread {spread}; trend with beat number r = {trend:+.2f}; held-out/training "
                 f"rms {out['time']['heldout_over_train_rms']:.2f}.")

    # --- operating regime
    reg: dict = {}
    p = data.regime.get(ch, data.outputs.get(ch))
    if p is not None:
        edges = np.nanpercentile(p[ok], [0, 25, 50, 75, 100])
        idx = np.clip(np.searchsorted(edges, p, side="right") - 1, 0, 3)
        reg["pressure_quartiles"] = [{"range": [float(edges[j]), float(edges[j + 1])],
                                      "mean": float(np.mean(r[ok & (idx == j)])),
                                      "rms": float(np.sqrt(np.mean(r[ok & (idx == j)] ** 2)))} for j in range(4)]
    if q is not None:
        qpos = q[ok & (q > 0)]
        qmed = float(np.median(qpos)) if qpos.size else 0.0
        sets = {"backflow (Q<0)": q < 0, f"low forward flow (0-{qmed:.0f} mL/s)": (q >= 0) & (q < qmed),
                f"high forward flow (>{qmed:.0f} mL/s)": q >= qmed}
        dq = data.regime.get("dq_dt_mLs2")
        if dq is not None:
            big = np.abs(dq) > 0.1 * np.nanmax(np.abs(dq))
            sets["flow rising"] = big & (dq > 0)
            sets["flow falling"] = big & (dq < 0)
            sets["flow steady"] = ~big
        reg["flow"] = {n: {"fraction_of_samples": float(np.mean(s[ok])),
                           "mean": float(np.mean(r[ok & s])) if (ok & s).any() else None,
                           "rms": float(np.sqrt(np.mean(r[ok & s] ** 2))) if (ok & s).any() else None}
                       for n, s in sets.items()}
    out["regime"] = reg
    if reg.get("flow"):
        f = {n: v["rms"] for n, v in reg["flow"].items() if v["rms"] is not None}
        hi = max(f, key=f.get)
        lo = min(f, key=f.get)
        words.append(f"By regime it is largest in {hi} (rms {f[hi]:.3g}) and smallest in {lo} ({f[lo]:.3g})"
                     + ("; by pressure quartile the rms runs "
                        + ", ".join(f"{v['rms']:.3g}" for v in reg['pressure_quartiles']) + " from low to high"
                        if "pressure_quartiles" in reg else "") + ".")

    # --- frequency
    # the same segment length for both spectra (a residual shorter than 8 s would otherwise get another grid)
    seg_s = min(8.0, float(np.isfinite(r[ok]).sum()) / fs)
    fr, pr = signals.welch_psd(r[ok], fs, seg_s)
    _, ps = signals.welch_psd(data.outputs[ch], fs, seg_s)
    df = fr[1] - fr[0]
    bands = []
    tot_r = float(pr.sum() * df) or 1.0
    for lo_hz, hi_hz in BANDS_HZ:
        sel = (fr >= lo_hz) & (fr < hi_hz)
        er, es = float(pr[sel].sum() * df), float(ps[sel].sum() * df)
        bands.append({"band_hz": [lo_hz, None if np.isinf(hi_hz) else hi_hz], "residual_fraction": er / tot_r,
                      "residual_over_signal_amplitude": float(np.sqrt(er / es)) if es > 0 else None})
    hr_hz = 1.0 / np.median(np.diff(data.beat_starts) / fs)
    kpk = int(np.argmax(pr[1:])) + 1
    out["frequency"] = {"bands": bands, "peak_hz": float(fr[kpk]), "heart_rate_hz": float(hr_hz),
                        "peak_harmonic": float(fr[kpk] / hr_hz)}
    bmax = max(bands, key=lambda b: b["residual_fraction"])
    words.append(f"In frequency {100 * bmax['residual_fraction']:.0f} % of the residual's power lies in "
                 f"{bmax['band_hz'][0]:g}-{format(bmax['band_hz'][1], 'g') if bmax['band_hz'][1] else 'up'} Hz; its spectrum "
                 f"peaks at {fr[kpk]:.2f} Hz (harmonic {fr[kpk] / hr_hz:.1f} of the {hr_hz:.2f} Hz beat rate).")

    # --- whiteness and independence from the inputs (on the held-out part)
    max_lag = int(0.3 * fs)
    rh_full = np.where(held_mask, r, np.nan)
    x = rh_full[np.isfinite(rh_full)]
    a = signals.acf(x, max_lag)
    band = 1.96 / np.sqrt(x.size)
    outside = float(np.mean(np.abs(a[1:]) > band))
    out["whiteness"] = {"acf_lag1": float(a[1]), "band": float(band), "fraction_outside_band": outside,
                        "expected_if_white": 0.05, "corr_time_samples": signals.integrated_corr_time(x, max_lag),
                        "white": bool(outside <= 0.10)}
    indep = {}
    for name, u in (("q_in_mLs", data.regime.get("q_in_mLs")), ("dq_dt_mLs2", data.regime.get("dq_dt_mLs2"))):
        if u is None:
            continue
        lags, c = signals.ccf(rh_full, np.where(held_mask, u, np.nan), max_lag)
        j = int(np.argmax(np.abs(c)))
        indep[name] = {"max_abs_ccf": float(abs(c[j])), "at_lag_s": float(lags[j] / fs), "band": float(band),
                       "fraction_outside_band": float(np.mean(np.abs(c) > band))}
    out["independence"] = indep
    words.append(f"Whiteness: {100 * outside:.0f} % of autocorrelation lags up to 0.3 s fall outside the 95 % "
                 f"band (5 % expected if white; lag-1 correlation {a[1]:.2f})."
                 + "".join(f" Cross-correlation with {n}: max |r| = {v['max_abs_ccf']:.2f} at {1000 * v['at_lag_s']:+.0f}"
                           f" ms ({100 * v['fraction_outside_band']:.0f} % of lags outside the band)."
                           for n, v in indep.items()))
    out["words"] = words
    return out


def _unit(ch: str) -> str:
    return ch.rsplit("_", 1)[-1] if "_" in ch else ""
