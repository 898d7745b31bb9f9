"""An experiment: the chamber diagnosis with each beat's pump flow replayed from its fitted half-sine.

The replay integrates the pump flow, so the flowmeter's noise is a random walk in the predicted volume
(``verify.diagnose.pump_waveform``). This runs the committed cases again with
``verify.diagnose.nominal.chamber.PUMP_WAVEFORM`` on, against the committed threshold, and pairs each row with
the committed one: the recording is the same (the synth draws it from the seed alone, and ``same_recording``
checks it), only the replayed flow differs. The replicate's fresh cases come first, then the benchmark's.

``python -m verify.benchmarks.chamber_pump_input OUT [--workers 2] [--sample replicate|benchmark|both]``
appends each row to OUT as it is done (a run given an existing OUT resumes it) and prints the paired scores.

CHOICE: an experiment, not the engine. The committed benchmark, replicate and threshold are the logged flow's;
adopting the fit means running all three again (docs/synth.md, session 15).
Never: rewrite the committed logs.
"""

from __future__ import annotations

import sys
from pathlib import Path

from verify.benchmarks.chamber_replicate import COMMITTED as REPLICATE
from verify.benchmarks.chamber_synth_experiment import COMMITTED as BENCHMARK
from verify.benchmarks.chamber_synth_experiment import map_committed, same_recording

SAMPLES = {"replicate": (REPLICATE,), "benchmark": (BENCHMARK,), "both": (REPLICATE, BENCHMARK)}


def pump_case(row: dict) -> dict:
    """One committed case diagnosed with the fitted pump flow: its row, with the fit's summary."""
    from ref.errors import KitError
    from ref.recording import Recording
    from verify.benchmarks.diagnose_chamber import case_row
    from verify.diagnose.bench_cases import diagnose_synth
    from verify.diagnose.nominal import chamber
    from verify.synth import synthesize

    eff, seed = row["effect"], int(row["seed"])
    syn = synthesize(eff, seed, float(row["duration_s"]))
    if not same_recording(syn.truth, row):
        raise KitError(f"{eff} seed {seed} does not synthesise the committed recording: the synth has changed "
                       "since the log was written", field="seed")
    was, chamber.PUMP_WAVEFORM = chamber.PUMP_WAVEFORM, True
    try:  # for this case only: a worker (or a test's process) goes on with the engine's own setting
        prepared = chamber.Chamber().prepare(Recording(syn.recording, syn.sidecar, f"synth-{eff}-{seed}"))
        return dict(case_row(diagnose_synth(syn, eff, seed)), pump_input=prepared.meta["pump_input"])
    finally:
        chamber.PUMP_WAVEFORM = was


def paired(committed: list[dict], rows: list[dict], names: tuple[str, str] = ("logged_flow", "fitted_pump")) -> dict:
    """Scores of both runs on the cases ``rows`` holds, and the cases whose first name changed; ``names`` are the
    keys of the ``committed`` run and of ``rows`` (the report's set-point paragraph pairs two committed runs)."""
    from verify.benchmarks.diagnose_chamber import score

    a, b = names
    new = {(r["effect"], r["seed"]): r for r in rows}
    old = [r for r in committed if (r["effect"], r["seed"]) in new]
    mine = [new[(r["effect"], r["seed"])] for r in old]
    keys = ("chamber_family_accuracy", "chamber_family_accuracy_ci95", "chamber_none_accuracy",
            "chamber_param_within_20pct")
    s_old, s_new = score(old), score(mine)
    return {"cases": len(old), a: {k: s_old.get(k) for k in keys}, b: {k: s_new.get(k) for k in keys},
            "changed": [{"effect": o["effect"], "seed": o["seed"], a: o["named"], b: n["named"]}
                        for o, n in zip(old, mine) if o["named"] != n["named"]],
            "param_changed": [{"effect": o["effect"], "seed": o["seed"], a: o["param_ok"], b: n["param_ok"]}
                              for o, n in zip(old, mine)
                              if o["correct"] and n["correct"] and o["param_ok"] != n["param_ok"]],
            "pump_fit_used": sum(bool((r.get("pump_input") or {}).get("used")) for r in mine)}


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json

    from ref.errors import KitError
    from verify.benchmarks.diagnose_chamber import read_log

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="the case log (JSON lines) to append to, or to resume")
    ap.add_argument("--sample", choices=sorted(SAMPLES), default="both")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    if a.workers < 1:
        print(f"error: --workers must be at least 1, got {a.workers}", file=sys.stderr)
        return 2
    try:
        logs = {str(p): read_log(p) for p in SAMPLES[a.sample]}
        cases = [r for rows in logs.values() for r in rows]
        rows = map_committed(pump_case, cases, (), a.out, a.workers, lambda r: f"named {r['named']}")
    except (KitError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({Path(p).stem: paired(c, rows) for p, c in logs.items()}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
