"""What a recalibration cannot absorb of a planted effect: its *footprint* (issue 6's benchmark analysis).

The synth sizes an effect by its *imprint*: the difference of two noiseless
closed-loop runs with and without it, at the same (perturbed) parameters. A
diagnosis never sees those parameters: it calibrates the bench's *(estimate)*
parameters first, and whatever part of the imprint a change of them mimics is
gone before any family is tried (a polytropic index looks like a smaller air
volume, a laminar orifice part like another orifice area). The footprint is what
is left: the noiseless closed loop with the effect against the noiseless closed
loop without it, the seven (estimate) parameters of ``verify.synth.PERTURB``
refitted (within twice their uncertainty) by this module's own least squares on
p_fluid, p_air, w and the valve command u, each relative to its noise (u: the
read-back's). ``footprint_rel_noise`` is the largest rms over p_fluid, p_air, w,
as ``size_rel_noise`` is for the imprint; u's is reported beside it.
``footprint_beat_rel_noise`` is the same refit's residual with a quadratic per
beat and channel taken out (``verify.synth.per_beat_rms``): what is left once
each beat is predicted from its own start (a proxy: ``verify.synth``'s per-beat footprint).

CHOICE: closed loop, not a replay on the logged commands as the diagnosis does:
an open-loop replay of a whole record drifts (an air leak integrates to hundreds
of noise rms), and the diagnosis's way round that, one shooting window per beat,
is its own machinery. Own machinery: the synth's own closed-loop run (``verify.synth._run``),
scipy's least squares on relative factors. Never: import ``verify.diagnose``.
"""

from __future__ import annotations

import numpy as np

from ref.bench_params import BENCH, Bench
from ref.plant_params import N_AUG

FIT_NFEV = 20  # trust-region steps at most (each with 7 more runs for the Jacobian)


def footprint(effect: str, seed: int, duration_s: float = 60.0, bench: Bench = BENCH,
              size_rel_noise: float | None = None, footprint_floor: bool = True) -> dict:
    """The footprint of ``synthesize(effect, seed, duration_s, size_rel_noise=..., footprint_floor=...)``'s planted
    effect after a refit of the (estimate) parameters: its rms per channel relative to noise (and the largest
    over p_fluid, p_air, w), the imprint's beside it, and the refitted factors with the true ones. The synth's
    own floor (``verify.synth.Refit``) is a cheaper chord refit; this full refit checks it."""
    from scipy.optimize import least_squares

    from verify import synth

    t = synth.synthesize(effect, seed, duration_s, bench, size_rel_noise=size_rel_noise,
                         footprint_floor=footprint_floor).truth
    if effect == "none":
        zero = {ch: 0.0 for ch in synth.FOOTPRINT_CHANNELS}
        return {"footprint_rel_noise": 0.0, "footprint_beat_rel_noise": 0.0, "footprint_rel_noise_by_channel": zero,
                "imprint_rel_noise_by_channel": dict(zero), "size_rel_noise": 0.0, "refit_factors": {},
                "true_factors": {}}
    aug = np.zeros(N_AUG)
    aug[t["slot"]] = synth.slot_value(t)
    op = t["operating"]
    keys = list(synth.PERTURB)
    f_true = {k: t["perturbed"]["factors"][k] for k in keys}
    true_bench = synth.bench_with_factors(bench, op, f_true)
    refit = synth.Refit(bench, true_bench, op, f_true, duration_s, seed,
                        synth._run(true_bench, op, duration_s, seed, np.zeros(N_AUG), noise=False).logger)
    target = refit.stack(synth._run(true_bench, op, duration_s, seed, aug, noise=False).logger)
    r0 = refit.ref - target  # the imprint itself, before any refit
    # scipy's own forward-difference Jacobian at every step, not the synth's chord: the check of it
    sol = least_squares(lambda f: refit.model(f) - target, refit.f0, bounds=refit.bounds, diff_step=1e-3,
                        x_scale=0.05, max_nfev=FIT_NFEV)
    chans = synth.FOOTPRINT_CHANNELS
    res, res0 = sol.fun.reshape(len(chans), -1), r0.reshape(len(chans), -1)
    rel = {ch: float(np.sqrt(np.mean(res[i] ** 2))) for i, ch in enumerate(chans)}
    return {"footprint_rel_noise": max(rel[ch] for ch in synth.NOISE_CHANNELS),
            "footprint_beat_rel_noise": max(synth.per_beat_rms(res[i], refit.beats)
                                            for i, ch in enumerate(chans) if ch in synth.NOISE_CHANNELS),
            "footprint_rel_noise_by_channel": rel,
            "imprint_rel_noise_by_channel": {ch: float(np.sqrt(np.mean(res0[i] ** 2))) for i, ch in enumerate(chans)},
            "size_rel_noise": t["size_rel_noise"],
            "refit_factors": dict(zip(keys, map(float, sol.x))),
            "true_factors": {k: float(v) for k, v in f_true.items()}}


def _row_footprint(row: dict) -> dict:
    fp = footprint(row["effect"], int(row["seed"]), float(row["duration_s"]))
    return dict(row, footprint_rel_noise=fp["footprint_rel_noise"],
                footprint_beat_rel_noise=fp["footprint_beat_rel_noise"],
                footprint_u_rel_noise=fp["footprint_rel_noise_by_channel"]["u_valve_mV"])


def add_footprints(log: str, out: str, workers: int = 1, missing_only: bool = False) -> list[dict]:
    """Every row of a chamber benchmark log (``verify.benchmarks.diagnose_chamber.read_log``) with its
    case's footprint added, written to ``out`` (atomically) in the log's order. ``missing_only`` keeps the
    footprint a row already has (rows of a resumed run whose recordings did not change)."""
    import json
    from concurrent.futures import ProcessPoolExecutor

    from ref.atomic import write_text
    from verify.benchmarks.diagnose_chamber import read_log

    rows = read_log(log)
    todo = [i for i, r in enumerate(rows) if not (missing_only and "footprint_rel_noise" in r)]
    with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        new = dict(zip(todo, pool.map(_row_footprint, [rows[i] for i in todo])))
    done = [new.get(i, r) for i, r in enumerate(rows)]
    write_text(out, "".join(json.dumps(r) + "\n" for r in done))
    return done


if __name__ == "__main__":
    import argparse
    import sys

    from ref.errors import KitError

    ap = argparse.ArgumentParser(description="add each case's footprint to a chamber benchmark log")
    ap.add_argument("log")
    ap.add_argument("out")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--missing-only", action="store_true", help="keep the footprints rows already have")
    a = ap.parse_args()
    try:
        add_footprints(a.log, a.out, a.workers, a.missing_only)
    except (KitError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)  # bad input, as the compliance CLI exits
