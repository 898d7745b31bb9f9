"""Calibrate the chamber nominal's naming threshold on synthetic bench recordings WITHOUT any effect.

`python -m verify.diagnose.calibrate_chamber [--n N] [--duration S]` writes
thresholds/chamber.json; `--later N` adds to it the later forward-search steps' thresholds, calibrated on N
recordings WITH one effect (seeds 60000+, the families in turn), keeping the first step's and their runs. A
first-step calibration writes the file anew without them: they were calibrated at the old first-step
thresholds, so `--later` must run again after it. `--extend` diagnoses N more recordings (`--n N`
without an effect, `--later N` with one) from the seed after the last one used (``null_seeds``,
``later_seeds``), and calibrates on the old runs and the new together. `--raw-evidence LOG` adds the
raw-evidence route's threshold, calibrated on the committed null runs' whole first-step rankings in LOG
(``add_raw_evidence``), nothing diagnosed again.
Each no-effect recording comes from `verify.synth`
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
import sys
import time
from pathlib import Path

import numpy as np

from ref.atomic import write_json
from ref.errors import KitError
from ref.recording import Recording
from verify.diagnose.engine import THRESHOLD_DIR, Engine
from verify.diagnose.nominal.chamber import Chamber
from verify.diagnose.null_runs import (alone_summary, alone_threshold, best_of, gated_threshold, later_row,
                                      later_summary, later_thresholds, null_row, null_summary, raw_evidence_summary,
                                      raw_evidence_threshold)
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
    """``later_row`` of the n one-effect records from ``seed0`` (seed s plants FAMILIES[(s - LATER_SEED0) % 15],
    so an extension keeps the turn), each diagnosed with the first step's thresholds ``first`` and infinite
    later ones: the rows where the first step named the truth."""
    nominal = Chamber()
    families = list(FAMILIES)
    rows = []
    for s in range(seed0, seed0 + n):
        effect = families[(s - LATER_SEED0) % len(families)]
        syn = synthesize(effect, s, duration_s)
        rec = Recording(syn.recording, syn.sidecar, f"synth-{effect}-{s}")
        thr = dict(first, heldout_improvement_later=math.inf, heldout_improvement_alone_later=math.inf)
        d = Engine(nominal, nominal.prepare(rec), threshold=thr).run()
        row = later_row(s, effect, d)
        print({"seed": s, "effect": effect, "first": d.steps[0]["added"], "row": row}, flush=True)
        if row is not None:
            rows.append(row)
    return rows


def _seed_text(ranges: list[list[int]]) -> str:
    return ", ".join(f"{a}-{b}" for a, b in ranges)


def add_later(n: int, duration_s: float, extend: bool = False) -> str:
    """Add the later steps' thresholds (``later_statistics``) to the committed thresholds/chamber.json; with
    ``extend``, from n more records after those of its ``later_seeds``, calibrated on its runs and theirs."""
    t0 = time.time()
    path = THRESHOLD_DIR / "chamber.json"
    data = json.loads(path.read_text())
    first = {k: float(data[k]) for k in ("heldout_improvement", "heldout_improvement_alone", "unexplained_chi2")}
    pair = [first["heldout_improvement"], first["heldout_improvement_alone"]]
    ranges, rows, seconds, at = [], [], 0.0, []
    if extend:
        ranges, rows, seconds = _committed(data, path, "later_seeds", "later_runs", "seconds_later",
                                           "later_duration_s", duration_s)
        at = [list(x) for x in _field(data, path, "later_diagnosed_at")]
    seed0 = ranges[-1][1] + 1 if ranges else LATER_SEED0
    rows += later_statistics(n, duration_s, first, seed0)
    ranges.append([seed0, seed0 + n - 1])
    at.append(pair)
    data.update(later_runs=rows, later_seeds=ranges, later_diagnosed_at=at, later_duration_s=duration_s,
                seconds_later=round(seconds + time.time() - t0, 1))
    data.update(_later_fields(data))
    write_json(path, data)
    return data["how_later"]


def _later_fields(data: dict) -> dict:
    """The later thresholds and their text from a threshold file's later runs, floored by its first step's."""
    rows, ranges, at = data["later_runs"], data["later_seeds"], data["later_diagnosed_at"]
    pair = (float(data["heldout_improvement"]), float(data["heldout_improvement_alone"]))
    gated, alone = later_thresholds(rows, pair, MARGIN)
    total = sum(b - a + 1 for a, b in ranges)
    when = "; ".join(f"{a}-{b} at {100 * g:.2f} % and {100 * al:.2f} %" for (a, b), (g, al) in zip(ranges, at))
    how = (f"{total} synthetic bench recordings of {float(data['later_duration_s']):g} s with one effect "
           f"(verify.synth seeds {_seed_text(ranges)}, the families in turn), diagnosed with the first step's "
           f"thresholds of their day ({when}) and none at later steps. {later_summary(rows, pair, MARGIN)}")
    return {"heldout_improvement_later": gated, "heldout_improvement_alone_later": alone, "how_later": how}


LATER_KEYS = ("heldout_improvement_later", "heldout_improvement_alone_later", "how_later", "later_runs",
              "later_seeds", "later_diagnosed_at", "later_duration_s", "seconds_later")


def calibrate_first(n: int, duration_s: float, extend: bool = False) -> str:
    """The first step's thresholds from n no-effect records (thresholds/chamber.json written anew); with
    ``extend``, from n more after those of its ``null_seeds``, calibrated on its runs and theirs.

    CHOICE (session 20): an extension keeps the later steps' runs and sets their thresholds again at the new
    first step's floor (``_later_fields``). A later run is a record whose first step named its one effect, and
    its second step what a false second name buys; a first-step threshold decides only whether the first
    name was made, not what the second step sees once it was, so the runs stay samples of what the later
    thresholds must stop. The thresholds each range was diagnosed at are stated. A calibration anew drops
    them (``--later`` runs again)."""
    t0 = time.time()
    path = THRESHOLD_DIR / "chamber.json"
    old = json.loads(path.read_text()) if extend else {}
    ranges, rows, seconds = (_committed(old, path, "null_seeds", "null_runs", "seconds", "null_duration_s", duration_s)
                             if extend else ([], [], 0.0))
    seed0 = ranges[-1][1] + 1 if ranges else SEED0
    rows += null_statistics(n, duration_s, seed0)
    ranges.append([seed0, seed0 + n - 1])
    total = sum(b - a + 1 for a, b in ranges)
    chi2 = np.array([r["chi2_final_profiled"] for r in rows])
    thr = gated_threshold(rows, FLOOR, MARGIN)
    how = (f"{total} synthetic bench recordings of {duration_s:g} s without any effect (verify.synth seeds "
           f"{_seed_text(ranges)}: random set points, pump and orifice, (estimate) parameters perturbed, "
           f"sensor noise and DAQ, RK4 x4 per tick); every chamber family fitted on the training beats, held-out "
           f"improvements profiled over the calibration's parameters within the training's uncertainty. "
           f"{null_summary(rows, FLOOR, MARGIN)} {alone_summary(rows, FLOOR, MARGIN)} "
           f"Unexplained: the final model's held-out chi2 per phase bin, "
           f"profiled, reached {chi2.max():.2f} (unprofiled nominal: {max(r['chi2_nominal'] for r in rows):.2f}); "
           f"threshold {CHI2_MARGIN} x.")
    out = {"nominal": "chamber", "heldout_improvement": thr,
           "heldout_improvement_alone": alone_threshold(rows, FLOOR, MARGIN),
           "unexplained_chi2": CHI2_MARGIN * float(chi2.max()),
           "how": how, "null_runs": rows, "null_seeds": ranges, "null_duration_s": duration_s,
           "seconds": round(seconds + time.time() - t0, 1)}
    out.update(_raw_evidence_fields(out, path))
    if all(k in old for k in LATER_KEYS):
        out.update({k: old[k] for k in LATER_KEYS})
        out.update(_later_fields(out))
    elif "later_runs" in old:
        out["how"] += " The later steps' thresholds were dropped: their file did not say what they were run at."
    write_json(path, out)
    return out["how"]


def _raw_evidence_fields(data: dict, path: Path) -> dict:
    """The raw-evidence threshold and its text from a threshold file's null runs (a KitError naming the file where
    a run has no statistic for it: runs calibrated before the route get it from ``add_raw_evidence``)."""
    rows = data["null_runs"]
    try:
        thr = raw_evidence_threshold(rows, FLOOR, MARGIN)
    except ValueError as exc:
        raise KitError(f"{exc}; add it with --raw-evidence LOG (the runs' rankings)", file=path,
                       field="null_runs") from None
    return {"raw_evidence_lower_bound": thr, "how_raw_evidence": raw_evidence_summary(rows, FLOOR, MARGIN)}


# the best_of statistics a committed null run and its ranking must agree on (the log keeps 4 figures)
_CHECKED_FAMILIES = ("best_family", "best_gated_family", "best_alone_family")
_CHECKED_VALUES = ("best_improvement", "best_gated_improvement", "best_alone_improvement")


def add_raw_evidence(rankings: str | Path) -> str:
    """Calibrate the raw-evidence threshold (``engine.passes_raw_evidence``) on the committed null runs without
    diagnosing them again: each run's whole first-step ranking is read from ``rankings`` (a case log of the same
    records, ``data/benchmarks/chamber_null_rankings.jsonl``), checked to give back the run's committed
    statistics, and its raw-evidence statistic added; thresholds/chamber.json is rewritten with the threshold
    (everything else as it was). A KitError, and the file unchanged, where a run has no ranking or its ranking
    does not give back its statistics."""
    from verify.benchmarks.diagnose_chamber import ROW_KEYS, read_log

    path = THRESHOLD_DIR / "chamber.json"
    data = json.loads(path.read_text())
    logged = {r["seed"]: r for r in read_log(rankings, (*ROW_KEYS, "ranking"))}
    runs = []
    for run in _field(data, path, "null_runs"):
        if run["seed"] not in logged:
            raise KitError("no ranking of this null run", file=rankings, field="seed", value=run["seed"])
        got = best_of(logged[run["seed"]]["ranking"])
        for k in _CHECKED_FAMILIES + _CHECKED_VALUES:
            same = (got[k] == run[k] if k in _CHECKED_FAMILIES
                    else math.isclose(got[k], run[k], rel_tol=1e-3, abs_tol=1e-6))
            if not same:
                raise KitError(f"seed {run['seed']}: its ranking gives {got[k]!r} where {path.name} has {run[k]!r}",
                               file=rankings, field=k, value=got[k])
        runs.append(dict(run, best_raw_evidence_family=got["best_raw_evidence_family"],
                         best_raw_evidence_lower_bound=got["best_raw_evidence_lower_bound"]))
    data["null_runs"] = runs
    data.update(_raw_evidence_fields(data, path))
    write_json(path, data)
    return data["how_raw_evidence"]


def _committed(data: dict, path, seeds_key: str, runs_key: str, seconds_key: str, duration_key: str,
               duration_s: float) -> tuple[list[list[int]], list[dict], float]:
    """A calibration's seed ranges, runs and seconds from its file, to extend at ``duration_s`` (a KitError where
    it has none, or where its records are of another duration: one calibration, one record length)."""
    if not data.get(seeds_key) or runs_key not in data:
        raise KitError("nothing to extend (calibrate without --extend first)", file=path, field=seeds_key,
                       value=data.get(seeds_key))
    if float(_field(data, path, duration_key)) != float(duration_s):
        raise KitError(f"its records are {data[duration_key]:g} s long; extend with --duration {data[duration_key]:g}",
                       file=path, field=duration_key, value=duration_s)
    return [list(r) for r in data[seeds_key]], list(data[runs_key]), float(data.get(seconds_key, 0.0))


def _field(data: dict, path, key: str):
    if key not in data:
        raise KitError("missing: the file does not say what its runs were (calibrate without --extend)",
                       file=path, field=key)
    return data[key]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--later", type=int, default=0, metavar="N",
                    help="add the later steps' thresholds from N one-effect records (the first step's are kept)")
    ap.add_argument("--extend", action="store_true",
                    help="N more records after the committed ones (--n N, or --later N), calibrated on all of them")
    ap.add_argument("--raw-evidence", metavar="LOG",
                    help="calibrate the raw-evidence threshold on the committed null runs' rankings in LOG "
                         "(nothing diagnosed)")
    args = ap.parse_args(argv)
    try:
        if args.raw_evidence:
            how = add_raw_evidence(args.raw_evidence)
        elif args.later:
            how = add_later(args.later, args.duration, args.extend)
        else:
            how = calibrate_first(args.n, args.duration, args.extend)
    except (KitError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(how)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
