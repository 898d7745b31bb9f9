"""The chamber benchmark's visible footprint: what the diagnosis's own calibration leaves of a planted effect.

A benchmark case's recording is run again from its truth (``verify.synth.replay_truth``),
without noise, once with the planted effect and once without it. The chamber nominal
is calibrated on each as the diagnosis calibrates it (``Engine.fit([])``: its Heun
replay, its beat windows, its training beats, its channel weights from the noisy
recording's noise estimate). The visible footprint of a channel is the rms, over the
held-out windows, of the difference of the two calibrated residuals, divided by that
channel's sensor noise rms (the synth's, as for the imprint). The case's figure,
``footprint_visible_rel_noise``, is the largest over p_fluid, p_air and w. Its phase-locked part,
``footprint_visible_locked_rel_noise``, is the same for the difference averaged over the held-out beats
per phase bin (``signals.phase_binned``, the engine's bins): what the beat-averaged held-out test can
see of it. A slow remainder that drifts from beat to beat counts in the first and not in the second.

It measures the diagnosis's view. That is why it lives here, and why the synth's
sizing never uses it: the synth must not share a shortcut with the diagnosis. It does
not say whether a family can explain what is left, only whether something is left.
For a missed case it tells apart an effect that the calibration absorbs (nothing left
to name) from one the naming fails to name (something left, named wrongly or not at all).

``python -m verify.benchmarks.chamber_visible`` adds the figure to every effect row of
the committed benchmark (``data/benchmarks/chamber.jsonl``) without diagnosing anything
again. It first checks that each case's recording is the committed one; the file is
rewritten atomically, and a run can resume from ``--log``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ref.errors import KitError

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "data" / "benchmarks" / "chamber.jsonl"
CHANNELS = ("p_fluid_mmHg", "p_air_mmHg", "w_mm")
FIELDS = ("footprint_visible_rel_noise", "footprint_visible_by_channel", "footprint_visible_locked_rel_noise")


def visible_footprint(syn) -> dict:
    """Per measured channel, the visible footprint of ``syn``'s planted effect (``verify.synth.Synth``), its
    largest as ``"max"``, and the phase-locked part per channel (``"locked"``) and largest
    (``"locked_max"``). An empty dict for a recording without an effect."""
    from ref.recording import Recording
    from verify.diagnose import signals
    from verify.diagnose.engine import Engine
    from verify.diagnose.locate import NBINS
    from verify.diagnose.nominal.chamber import Chamber
    from verify.synth import replay_truth

    truth = syn.truth
    if truth["effect"] == "none":
        return {}
    nominal = Chamber()
    noisy = nominal.prepare(Recording(syn.recording, syn.sidecar, "noisy"))
    fits = []
    for with_effect in (True, False):
        rec = replay_truth(truth, effect=with_effect, noise=False)
        data = nominal.prepare(Recording(rec, syn.sidecar, f"noiseless-{with_effect}"))
        # CHOICE: the weights the diagnosis gives this recording (its noise estimate from the noisy one); a
        # noiseless recording's own estimate is ~0 and would weight the channels arbitrarily
        data.noise_sd = dict(noisy.noise_sd)
        eng = Engine(nominal, data)
        fits.append((eng, eng.fit([])))
    (eng1, fit1), (eng0, fit0) = fits
    held = eng1.held_mask & eng0.held_mask  # the pump and the set points are the same: the same windows
    out: dict = {"locked": {}}
    for ch in CHANNELS:
        d = np.where(held, fit1.resid[ch] - fit0.resid[ch], np.nan)
        noise = truth["noise_rms"][ch]
        out[ch] = float(np.sqrt(np.nanmean(d[held] ** 2)) / noise)
        mean, _se, _n = signals.phase_binned(d, eng1.beat, eng1.phase, eng1.beats_held, NBINS)
        out["locked"][ch] = float(np.sqrt(np.nanmean(mean ** 2)) / noise)
    out["max"] = max(out[ch] for ch in CHANNELS)
    out["locked_max"] = max(out["locked"].values())
    return out


def visible_case(row: dict) -> dict:
    """A committed effect row with its visible footprint added; a KitError if the synth no longer makes the
    committed recording (its figure would be of another recording)."""
    from verify.benchmarks.chamber_synth_experiment import same_recording
    from verify.synth import synthesize

    eff, seed = row["effect"], int(row["seed"])
    syn = synthesize(eff, seed, float(row["duration_s"]))
    if not same_recording(syn.truth, row):
        raise KitError("the synth no longer makes this case's committed recording; re-run the benchmark",
                       file=str(COMMITTED), field=f"{eff} {seed}", value=syn.truth.get("parameters"))
    return dict(row, **row_fields(visible_footprint(syn)))


def row_fields(v: dict) -> dict:
    """The benchmark row's fields for a ``visible_footprint`` (None for a case without an effect)."""
    return {"footprint_visible_rel_noise": v.get("max"),
            "footprint_visible_by_channel": {ch: v[ch] for ch in CHANNELS} if v else None,
            "footprint_visible_locked_rel_noise": v.get("locked_max")}


def add_to_committed(rows: list[dict], log: str | None, workers: int) -> list[dict]:
    """``rows`` with the visible footprint on each effect row (no-effect rows get None); nothing else changes."""
    from verify.benchmarks.chamber_synth_experiment import map_committed

    effect_rows = [r for r in rows if r["effect"] != "none"]
    done = map_committed(visible_case, effect_rows, (), log, workers,
                         lambda r: f"visible {r['footprint_visible_rel_noise']:.3g} x noise "
                         f"({r['footprint_visible_locked_rel_noise']:.3g} phase-locked), named {r['named']}")
    by_case = {(r["effect"], r["seed"]): r for r in done}
    out = []
    for r in rows:
        new = by_case.get((r["effect"], r["seed"]), dict(r, **row_fields({})))
        assert {k: new[k] for k in r if k not in FIELDS} == {k: r[k] for k in r if k not in FIELDS}
        out.append(new)
    return out


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json

    from ref.atomic import write_text
    from verify.benchmarks.diagnose_chamber import read_log, score

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", default=str(COMMITTED), help="the benchmark rows to add the figure to (rewritten)")
    ap.add_argument("--log", help="a case log to resume")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    try:
        rows = read_log(a.rows)
        before = score(rows)
        new = add_to_committed(rows, a.log, a.workers)
        after = score(new)
    except (KitError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for key in ("chamber_family_accuracy", "chamber_none_accuracy", "chamber_param_within_20pct"):
        assert before[key] == after[key], key  # a figure added, nothing re-scored
    write_text(a.rows, "".join(json.dumps(r) + "\n" for r in new))
    print(json.dumps({k: after.get(k) for k in ("chamber_detection_curve_visible",
                                                 "chamber_detection_curve_visible_locked")}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
