"""Benchmark: what the chamber diagnosis leaves on no-effect recordings, and why (issue 6).

Keys (``verify.diagnose.replay_floor``; held-out chi-square per phase bin of the
beat-averaged p_fluid/p_air residual, 1 = noise floor; median over the threshold's
own calibration seeds 5000+): ``chamber_null_chi2_fitted`` (the diagnosis's
calibrated nominal), ``chamber_null_chi2_truth`` (the true parameters),
``chamber_null_chi2_fitted_clean_inputs`` and ``chamber_null_chi2_truth_clean_inputs``
(the same recordings without the logger's flowmeter and read-back noise), and the
per-seed rows with the fitted/true parameter ratios. Full: 6 seeds of 60 s (about
2 min); quick: 2 seeds of 30 s. Runs only when named (``--only diagnose_replay_floor``):
it explains the family benchmark's misses, it is not a goal. Never: assert a goal.
"""

from __future__ import annotations

ORDER = 62
SEED0 = 5000  # verify.diagnose.calibrate_chamber's no-effect seeds


def run(quick: bool, explicit: bool = False) -> dict:
    if not explicit:
        return {"chamber_null_floor": "not run: compliance bench --json --only diagnose_replay_floor"}
    from verify.diagnose.replay_floor import null_floors

    n, dur = (2, 30.0) if quick else (6, 60.0)
    res = null_floors(range(SEED0, SEED0 + n), dur)
    out = {f"chamber_null_chi2_{k}": round(v, 3) for k, v in res["median"].items()}
    out["chamber_null_floor_rows"] = res["rows"]
    out["chamber_null_floor_setup"] = f"{n} no-effect recordings of {dur:g} s, seeds {SEED0}-{SEED0 + n - 1}"
    return out
