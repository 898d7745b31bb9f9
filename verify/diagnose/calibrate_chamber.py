"""Calibrate the chamber nominal's naming threshold on synthetic bench recordings WITHOUT any effect.

`python -m verify.diagnose.calibrate_chamber [--n N] [--duration S]` writes
thresholds/chamber.json; `--later N` adds to it the later forward-search steps' thresholds, calibrated on N
recordings WITH one effect (seeds 60000+, the families in turn), keeping the first step's and their runs. A
first-step calibration writes the file anew without them: they were calibrated at the old first-step
thresholds, so `--later` must run again after it. Each no-effect recording comes from `verify.synth`
(random operating conditions, (estimate) parameters perturbed, sensor noise,
DAQ, RK4 with 4 steps per tick unlike the diagnosis's Heun replay); every
applicable chamber family is fitted and its held-out improvement recorded; the
threshold is a margin above the largest improvement bought without an effect.
Seeds 5000+ are used here. The benchmark's run from 100 to 8509 (``diagnose_chamber.benchmark_cases``), so
one of its cases, fluid_inertance seed 5004, is the calibration's record 5004 with the effect added (the
synth draws the operating point, the parameters and the noise from the seed alone): found in session 14, when
this said the benchmark's seeds were all below 5000. It moved neither threshold (``thresholds/chamber.json``):
no family passed the other tests on it (the naming threshold is its floor), and its chi2 (1.03) is not the
largest (1.31, seed 5000).
Never: run at diagnosis time.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from ref.atomic import write_json
from ref.recording import Recording
from verify.diagnose.engine import THRESHOLD_DIR, Engine
from verify.diagnose.nominal.chamber import Chamber
from verify.diagnose.null_runs import (alone_summary, alone_threshold, gated_threshold, later_row, later_summary,
                                      later_thresholds, null_row, null_summary)
from verify.synth import FAMILIES, synthesize

MARGIN = 1.25      # CHOICE: threshold = 1.25 x the largest gated null improvement (and at least 5 %); the
                   # held-out-alone threshold the same margin over the largest the raw test let through (session 17)
FLOOR = 0.05
CHI2_MARGIN = 2.0
SEED0 = 5000
LATER_SEED0 = 60000  # no benchmark, replicate, calibration or experiment uses these


def null_statistics(n: int, duration_s: float, seed0: int = SEED0) -> list[dict]:
    nominal = Chamber()
    rows = []
    for s in range(seed0, seed0 + n):
        syn = synthesize("none", s, duration_s)
        rec = Recording(syn.recording, syn.sidecar, f"synth-none-{s}")
        eng = Engine(nominal, nominal.prepare(rec), threshold={"heldout_improvement": np.inf,
                                                               "unexplained_chi2": np.inf})
        d = eng.run()
        row = null_row(s, d, len(eng.candidates))
        row.update(chi2_nominal=float(max(d.fit["heldout_chi2_per_bin_before"].values())),
                   # the unexplained test's own statistic: the final model's profiled chi2
                   chi2_final_profiled=float(np.nanmax(list(d.fit["heldout_chi2_per_bin_after_profiled"].values()))))
        rows.append(row)
        print(rows[-1], flush=True)
    return rows


def later_statistics(n: int, duration_s: float, first: dict, seed0: int = LATER_SEED0) -> list[dict]:
    """``later_row`` of n one-effect records (the families in FAMILIES order, in turn), each diagnosed with the
    first step's thresholds ``first`` and infinite later ones: the rows where the first step named the truth."""
    nominal = Chamber()
    families = list(FAMILIES)
    rows = []
    for i, s in enumerate(range(seed0, seed0 + n)):
        effect = families[i % len(families)]
        syn = synthesize(effect, s, duration_s)
        rec = Recording(syn.recording, syn.sidecar, f"synth-{effect}-{s}")
        thr = dict(first, heldout_improvement_later=math.inf, heldout_improvement_alone_later=math.inf)
        d = Engine(nominal, nominal.prepare(rec), threshold=thr).run()
        row = later_row(s, effect, d)
        print({"seed": s, "effect": effect, "first": d.steps[0]["added"], "row": row}, flush=True)
        if row is not None:
            rows.append(row)
    return rows


def add_later(n: int, duration_s: float) -> str:
    """Add the later steps' thresholds (``later_statistics``) to the committed thresholds/chamber.json."""
    t0 = time.time()
    path = THRESHOLD_DIR / "chamber.json"
    data = json.loads(path.read_text())
    first = {k: float(data[k]) for k in ("heldout_improvement", "heldout_improvement_alone", "unexplained_chi2")}
    rows = later_statistics(n, duration_s, first)
    pair = (first["heldout_improvement"], first["heldout_improvement_alone"])
    gated, alone = later_thresholds(rows, pair, MARGIN)
    how = (f"{n} synthetic bench recordings of {duration_s:g} s with one effect (verify.synth seeds "
           f"{LATER_SEED0}-{LATER_SEED0 + n - 1}, the families in turn), diagnosed with the first step's thresholds "
           f"and none at later steps. {later_summary(rows, pair, MARGIN)}")
    data.update(heldout_improvement_later=gated, heldout_improvement_alone_later=alone, how_later=how,
                later_runs=rows, seconds_later=round(time.time() - t0, 1))
    write_json(path, data)
    return how


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--later", type=int, default=0, metavar="N",
                    help="add the later steps' thresholds from N one-effect records (the first step's are kept)")
    args = ap.parse_args(argv)
    if args.later:
        print(add_later(args.later, args.duration))
        return 0
    t0 = time.time()
    rows = null_statistics(args.n, args.duration)
    chi2 = np.array([r["chi2_final_profiled"] for r in rows])
    thr = gated_threshold(rows, FLOOR, MARGIN)
    how = (f"{args.n} synthetic bench recordings of {args.duration:g} s without any effect (verify.synth seeds "
           f"{SEED0}-{SEED0 + args.n - 1}: random set points, pump and orifice, (estimate) parameters perturbed, "
           f"sensor noise and DAQ, RK4 x4 per tick); every chamber family fitted on the training beats, held-out "
           f"improvements profiled over the calibration's parameters within the training's uncertainty. "
           f"{null_summary(rows, FLOOR, MARGIN)} {alone_summary(rows, FLOOR, MARGIN)} "
           f"Unexplained: the final model's held-out chi2 per phase bin, "
           f"profiled, reached {chi2.max():.2f} (unprofiled nominal: {max(r['chi2_nominal'] for r in rows):.2f}); "
           f"threshold {CHI2_MARGIN} x.")
    out = {"nominal": "chamber", "heldout_improvement": thr,
           "heldout_improvement_alone": alone_threshold(rows, FLOOR, MARGIN),
           "unexplained_chi2": CHI2_MARGIN * float(chi2.max()),
           "how": how, "null_runs": rows, "seconds": round(time.time() - t0, 1)}
    write_json(THRESHOLD_DIR / "chamber.json", out)
    print(how)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
