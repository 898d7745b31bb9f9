"""Benchmark: the chamber diagnosis on synthetic bench recordings (issue 6).

Keys: ``diagnose_60s_s`` (wall seconds to read and diagnose one 60 s bench
recording, numba warm; goal <= 60 on 2 cores) with its CPU seconds; and the
family benchmark over recordings from ``verify.synth`` with one concealed
effect each (seeds below 5000; the threshold was calibrated on seeds 5000+):
``chamber_family_accuracy`` (right family named first), ``chamber_none_accuracy``
(no-effect recordings answered ``none``), ``chamber_param_within_20pct`` (of the
correctly named, the planted parameter fitted within 20 %), ``chamber_family_in_tie_accuracy`` (the planted
family named first or reported tied with the one named: not a goal), plus
``chamber_detection_curve`` (accuracy per effect-size bin relative to noise) and, where every effect row
has the figure, curves against what a recalibration leaves of the effect: the synth's refit
(``..._footprint_refit``, per beat ``..._footprint_beat``) and the diagnosis's own calibration without
noise (``chamber_detection_curve_visible``, its phase-locked part ``..._visible_locked``,
``verify.benchmarks.chamber_visible``).
Full: 5 recordings per family and 10 without effect, 60 s each; quick: 1 per
family and 2 without, 20 s each (all fifteen families of verify.synth since
issue 6 made the last seven real: the full run is an estimated 2 hours on 2 cores, a round of
17 cases about 22 minutes).
Channel-specific families (sensor_gain_offset, sensor_lag, channel_skew) are
compared on the planted channel's hypothesis. Never: assert a goal.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path
from typing import Sequence

import numpy as np

ORDER = 61
SEED0 = 100


def _diagnose_file(path: Path):
    from ref.recording import read_recording
    from verify.diagnose.engine import diagnose
    from verify.diagnose.nominal.chamber import Chamber

    return diagnose(read_recording(path), Chamber())


def time_60s(quick: bool) -> dict:
    from verify.synth import synthesize, write_synth

    with tempfile.TemporaryDirectory() as tmp:
        path = write_synth(synthesize("none", SEED0 - 1, 60.0), tmp)
        t0, c0 = time.perf_counter(), time.process_time()
        _diagnose_file(path)  # first run includes numba cache loading (as a user's first call does)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    # CPU seconds too: on a shared machine the wall time mostly measures the neighbours
    return {"diagnose_60s_s": round(wall, 2), "diagnose_60s_cpu_s": round(cpu, 2)}


def planted_hypothesis(truth: dict) -> tuple[str, str, float]:
    """The hypothesis key, effect parameter and true value a one-effect truth is scored on."""
    key = truth["effect"]
    par = truth["parameters"]
    if key == "sensor_gain_offset":
        return f"sensor_gain_offset[{par['channel']}]", "gain", par["gain"]
    if "channel" in par:  # sensor_lag, channel_skew: one hypothesis per channel, the first other parameter
        name, true = next((k, v) for k, v in par.items() if k != "channel")
        return f"{key}[{par['channel']}]", name, true
    name, true = next(iter(par.items()))
    return key, name, true


def _param_ok(diag, truth: dict) -> bool | None:
    key, name, true = planted_hypothesis(truth)
    fitted = diag.parameters["final"].get(f"{key}.{name}")
    if fitted is None or fitted["value"] is None:
        return None
    return bool(abs(fitted["value"] - true) <= 0.2 * abs(true))


def _setup(quick: bool) -> tuple[int, int, float]:
    """(recordings per family, recordings without effect, seconds each). COMPLIANCE_CHAMBER_SAMPLE
    ("N_FAMILY,N_NONE,SECONDS") runs a smaller sample of the same seeds; the output says which ran."""
    import os

    env = os.environ.get("COMPLIANCE_CHAMBER_SAMPLE")
    if env:
        try:
            a, b, c = env.split(",")
            return int(a), int(b), float(c)
        except ValueError as exc:
            from ref.errors import KitError

            raise KitError("expected N_FAMILY,N_NONE,SECONDS", field="COMPLIANCE_CHAMBER_SAMPLE", value=env) from exc
    return (1, 2, 20.0) if quick else (5, 10, 60.0)


def benchmark_cases(n_fam: int, n_none: int, seed0: int = SEED0) -> list[tuple[str, int]]:
    """(effect, seed) of every case, in rounds: the k-th recording of every family, then that round's
    share of the no-effect ones, so a run stopped early still covers every family and some no-effect
    cases. The seeds are those of the plain family-major listing (seed0 + 100 i + k), whatever the order;
    another ``seed0`` gives another sample of the same design (``chamber_replicate``)."""
    from verify.synth import FAMILIES

    listing = [(f, k) for f in FAMILIES for k in range(n_fam)] + [("none", k) for k in range(n_none)]
    seed = {case: seed0 + 100 * i + case[1] for i, case in enumerate(listing)}
    rounds = max(n_fam, 1)
    order = []
    for r in range(rounds):
        order += [(f, r) for f in FAMILIES if r < n_fam]
        order += [("none", j) for j in range(n_none) if j % rounds == r]
    return [(eff, seed[(eff, k)]) for eff, k in order]


def case_row(r: dict) -> dict:
    """One diagnosed case, scored against its truth (the rows ``score`` reads)."""
    from types import SimpleNamespace

    from verify.benchmarks.chamber_visible import row_fields

    eff = r["effect"]
    ok = r["named"] == eff
    return {"effect": eff, "seed": r["seed"], "named": r["named"], "effects": r.get("effects"), "correct": ok,
            "size_rel_noise": r["truth"]["size_rel_noise"], "seconds": round(r["timing_s"], 1),
            "duration_s": r["truth"]["duration_s"], "operating_redraws": r["truth"].get("operating_redraws", 0),
            "footprint_enlarged": bool(r["truth"].get("footprint_enlarged", False)),
            "footprint_rel_noise_refit": r["truth"].get("footprint_rel_noise_refit"),
            "footprint_beat_rel_noise_refit": r["truth"].get("footprint_beat_rel_noise_refit"),
            **({"footprint_beat_replay_rel_noise": r["truth"]["footprint_beat_replay_rel_noise"]}
               if "footprint_beat_replay_rel_noise" in r["truth"] else {}),
            **row_fields(r.get("visible") or {}),
            "param_ok": (_param_ok(SimpleNamespace(parameters=r["parameters"]), r["truth"])
                         if ok and eff != "none" else None),
            "ranking": compact_ranking(r.get("ranking")), "unexplained": r.get("unexplained"),
            "truth_parameters": r["truth"].get("parameters")}


def compact_ranking(ranking: list[dict] | None) -> list[dict] | None:
    """A case's first-step ranking as the log keeps it: per candidate its held-out improvements, the
    information criteria, its aliases and fitted effect parameters (values), numbers to 4 significant
    digits. Enough to re-score the first name under another threshold or naming test without re-running."""
    if ranking is None:
        return None

    def g(x):
        return float(f"{x:.4g}") if isinstance(x, float) else x

    return [{k: ({p: g(v["value"]) for p, v in val.items()} if k == "parameters" else g(val))
             for k, val in row.items()} for row in ranking]


ROW_KEYS = ("effect", "seed", "named", "correct", "size_rel_noise", "param_ok")


def read_log(path: str | Path, keys: Sequence[str] = ROW_KEYS) -> list[dict]:
    """The rows of a case log (one JSON object per line, each with ``keys``); a bad line is an error naming file
    and line."""
    import json

    from ref.errors import KitError

    rows = []
    with open(path) as fh:
        for i, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as exc:
                raise KitError(f"not a JSON line: {exc.msg}", file=str(path), row=i,
                               value=line.strip()[:60]) from exc
            missing = [k for k in keys if not isinstance(row, dict) or k not in row]
            if missing:
                raise KitError(f"missing from the case row (a row needs {', '.join(keys)})", file=str(path),
                               row=i, field=missing[0])
            rows.append(row)
    return rows


def wilson_ci95(k: int, n: int) -> list[float] | None:
    """The Wilson score interval (95 %) of a proportion ``k``/``n``; None for no trials.

    CHOICE: Wilson, not the normal approximation, which leaves [0, 1] and collapses to a point at 0/n and
    n/n (the benchmark's no-effect score is often 10/10)."""
    if n <= 0:
        return None
    z2 = 1.959963984540054 ** 2
    p = k / n
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = math.sqrt(z2 * (p * (1 - p) / n + z2 / (4 * n * n))) / (1 + z2 / n)
    return [max(0.0, centre - half), min(1.0, centre + half)]


def in_named_tie(row: dict) -> bool:
    """Whether an effect row's planted family is named first, or is one of the aliases the named hypothesis is
    reported tied with (``aliases``: held-out errors the recording cannot tell apart, each with a bench check).
    Not the issue's goal, which counts the first name only."""
    if row["correct"]:
        return True
    sig = [x for x in row.get("ranking") or [] if x.get("significant")]
    named = next((x for x in sig if x["key"].split("[")[0] == row["named"]), None)
    return any(a.split("[")[0] == row["effect"] for a in (named or {}).get("aliases") or [])


def score(rows: list[dict]) -> dict:
    """The benchmark's keys from scored rows (all of a run, or the rows a stopped run logged). Each accuracy
    has its 95 % interval beside it (``..._ci95``, ``wilson_ci95``): what the number of cases allows.
    ``chamber_family_in_tie_accuracy``: the planted family named first or reported tied with it (``in_named_tie``)."""
    eff_rows = [r for r in rows if r["effect"] != "none"]
    none_rows = [r for r in rows if r["effect"] == "none"]
    named_ok = [r for r in eff_rows if r["correct"]]
    out = {}
    for key, hits in (("chamber_family_accuracy", [bool(r["correct"]) for r in eff_rows]),
                      ("chamber_family_in_tie_accuracy", [in_named_tie(r) for r in eff_rows]),
                      ("chamber_none_accuracy", [bool(r["correct"]) for r in none_rows]),
                      ("chamber_param_within_20pct", [bool(r["param_ok"]) for r in named_ok])):
        out[key] = float(np.mean(hits)) if hits else None
        out[key + "_ci95"] = wilson_ci95(sum(hits), len(hits))
    out.update({
        "chamber_detection_curve": _curve(eff_rows, "size_rel_noise", SIZE_BINS), "chamber_cases": rows,
        "chamber_cases_run": {"effect": len(eff_rows), "none": len(none_rows)},
    })
    # Accuracy against what a recalibration leaves of the effect, only where every effect row has the figure (a
    # curve of some rows would mix records): verify.synth_footprint's full refit (closed loop), the synth's own
    # chord refit (closed loop), that refit per beat (a quadratic per beat taken out: a proxy), the nominal
    # replayed beat by beat from the true start states and refitted (verify.synth_beat_replay: the faithful
    # per-beat footprint; the floor of the beat_floor experiment), and the diagnosis's own calibration without
    # noise (chamber_visible).
    for key, fig, bins in (("chamber_detection_curve_footprint", "footprint_rel_noise", FOOTPRINT_BINS),
                           ("chamber_detection_curve_footprint_refit", "footprint_rel_noise_refit", FOOTPRINT_BINS),
                           ("chamber_detection_curve_footprint_beat", "footprint_beat_rel_noise_refit",
                            FOOTPRINT_BINS),
                           ("chamber_detection_curve_footprint_beat_replay", "footprint_beat_replay_rel_noise",
                            FOOTPRINT_BINS),
                           ("chamber_detection_curve_visible", "footprint_visible_rel_noise", VISIBLE_BINS),
                           ("chamber_detection_curve_visible_locked", "footprint_visible_locked_rel_noise",
                            VISIBLE_BINS)):
        if eff_rows and all(r.get(fig) is not None for r in eff_rows):
            out[key] = _curve(eff_rows, fig, bins)
    return out


# imprint / noise (the synth draws 0.3-0.7; an enlarged orifice_law record reaches 300); the top edge a
# finite number so the curve stays plain JSON
SIZE_BINS = (0.0, 0.4, 0.55, 0.7, 1e6)
FOOTPRINT_BINS = (0.0, 0.05, 0.1, 0.2, 1e6)  # footprint / noise
# visible footprint / noise: the open-loop replay unmasks what the controller hides (up to ~11 x noise); the
# absorbed records leave under 0.06 of it phase-locked
VISIBLE_BINS = (0.0, 0.05, 0.1, 0.2, 0.5, 1e6)


def _curve(rows: list[dict], key: str, bins: Sequence[float]) -> list[dict]:
    curve = []
    for lo, hi in zip(bins[:-1], bins[1:]):
        sel = [r for r in rows if lo <= r[key] < hi]
        curve.append({key: [lo, hi], "n": len(sel),
                      "accuracy": float(np.mean([r["correct"] for r in sel])) if sel else None})
    return curve


def family_benchmark(quick: bool) -> dict:
    """Every case diagnosed and scored. COMPLIANCE_CHAMBER_LOG names a file that gets one JSON line per
    case as it finishes (``python -m verify.benchmarks.diagnose_chamber --score FILE`` scores it). A run
    given an existing log resumes it: a case already logged at the same duration is scored from its row,
    not run again (the log must come from the same code; delete it to start afresh)."""
    import os

    from verify.synth import FAMILIES

    n_fam, n_none, dur = _setup(quick)
    rows, resumed = run_logged(benchmark_cases(n_fam, n_none), dur, os.environ.get("COMPLIANCE_CHAMBER_LOG"))
    out = score(rows)
    out["chamber_cases_resumed"] = resumed
    out["chamber_benchmark_setup"] = f"{n_fam} per family x {len(FAMILIES)} families + {n_none} none, {dur:g} s each"
    return out


def run_logged(cases: Sequence[tuple[str, int]], duration_s: float, log: str | None,
               workers: int | None = None) -> tuple[list[dict], int]:
    """The scored rows (``case_row``) of ``cases``, and how many came from ``log``: a case ``log`` already holds at
    the same duration is taken from it, the others are diagnosed (``bench_cases.run_cases``) and appended to it
    as each finishes. The logged rows come first."""
    import sys

    from verify.benchmarks.case_log import append, open_log
    from verify.diagnose.bench_cases import run_cases

    logged = open_log(log, lambda r: (r["effect"], r["seed"]), accept=lambda r: r.get("duration_s") == duration_s)
    rows = [logged[c] for c in cases if c in logged]
    resumed = len(rows)

    def progress(r: dict) -> None:
        rows.append(case_row(r))
        print(f"  chamber case {r['effect']} seed {r['seed']}: named {r['named']} ({r['timing_s']:.0f} s)",
              file=sys.stderr, flush=True)
        append(log, rows[-1])

    run_cases([c for c in cases if c not in logged], duration_s, workers=workers, progress=progress)
    return rows, resumed


def run(quick: bool, explicit: bool = False) -> dict:
    """The family benchmark takes an estimated 2 hours in full (85 diagnoses of 60 s recordings on 2 cores), so
    it runs only when this group is named: `compliance bench --only diagnose_chamber`."""
    out = time_60s(quick)
    if explicit:
        out.update(family_benchmark(quick))
    else:
        out["chamber_family_benchmark"] = "not run: compliance bench --json --only diagnose_chamber"
    return out


if __name__ == "__main__":
    import json
    import sys

    from ref.errors import KitError

    if "--score" in sys.argv:
        try:
            res = score(read_log(sys.argv[sys.argv.index("--score") + 1]))
        except (KitError, OSError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(2)  # bad input, as the compliance CLI exits
        res.pop("chamber_cases")
    else:
        res = time_60s(True) if "--time-only" in sys.argv else run("--quick" in sys.argv)
    print(json.dumps(res, indent=1))
