"""Calibrate the Windkessel nominal's naming threshold on synthetic recordings WITHOUT any effect.

`python -m verify.diagnose.calibrate [--n N]` writes thresholds/windkessel2.json.
For each no-effect recording (synth_lumped: random Windkessel parameters and
operating conditions, FDA-level noise and filtering, an RK4 0.25 ms
integration unlike the diagnosis's Heun 4 ms) every applicable family is fitted
and its held-out improvement recorded; the threshold is a margin above the
largest improvement bought without an effect by a family that passed the other
naming tests (``null_runs``, as the chamber's calibration). Seeds 1000+ are used
here; the benchmark uses seeds below 1000. Never: run at diagnosis time.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ref.atomic import write_json
from verify.diagnose.engine import THRESHOLD_DIR, Engine
from verify.diagnose.nominal.windkessel import Windkessel2
from verify.diagnose.null_runs import gated_threshold, null_row, null_summary
from verify.diagnose.synth_lumped import make_recording

MARGIN = 1.5       # CHOICE: threshold = 1.5 x the largest gated null improvement (and at least 2 %)
FLOOR = 0.02
CHI2_MARGIN = 2.0  # CHOICE: unexplained when the held-out chi2 per bin is 2 x the largest null value
SEED0 = 1000


def null_statistics(n: int, seed0: int = SEED0) -> list[dict]:
    nominal = Windkessel2()
    rows = []
    for s in range(seed0, seed0 + n):
        rec, _ = make_recording(None, s)
        eng = Engine(nominal, nominal.prepare(rec), threshold={"heldout_improvement": np.inf,
                                                               "unexplained_chi2": np.inf})
        d = eng.run()
        row = null_row(s, d, len(eng.candidates))
        row["chi2_nominal"] = float(d.fit["heldout_chi2_per_bin_before"][nominal.outputs[0]])
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=30)
    args = ap.parse_args(argv)
    t0 = time.time()
    rows = null_statistics(args.n)
    chi2 = np.array([r["chi2_nominal"] for r in rows])
    thr = gated_threshold(rows, FLOOR, MARGIN)
    thr_chi2 = CHI2_MARGIN * float(chi2.max())
    how = (f"{args.n} synthetic Windkessel recordings without any effect (synth_lumped seeds "
           f"{SEED0}-{SEED0 + args.n - 1}: random R, C, P_venous and pump conditions, FDA-level noise and "
           f"10/55 Hz filtering, RK4 at 0.25 ms); every applicable family fitted on the training beats; the "
           f"held-out improvement is of the beat-averaged residual (power removed over the larger of that power "
           f"and its noise floor). {null_summary(rows, FLOOR, MARGIN)} Unexplained: held-out chi2 per phase bin "
           f"of the nominal residual reached {chi2.max():.2f} without an effect; threshold {CHI2_MARGIN} x that.")
    out = {"nominal": "windkessel2", "heldout_improvement": thr, "unexplained_chi2": thr_chi2, "how": how,
           "null_runs": rows, "seconds": round(time.time() - t0, 1)}
    write_json(THRESHOLD_DIR / "windkessel2.json", out)
    print(how)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
