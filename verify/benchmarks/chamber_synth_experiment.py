"""An experiment on the chamber benchmark's synth: the committed cases re-synthesised with other synth options.

Every case of the committed chamber benchmark (``data/benchmarks/chamber.jsonl``)
is synthesised again with ``verify.synth.synthesize(..., **options)``. A case whose
recording is the committed one (the same truth: parameters, size, redraws and
enlargement, to the last bit) keeps its committed row, since the diagnosis is
deterministic; the others are diagnosed as the benchmark diagnoses them
(``verify.diagnose.bench_cases.diagnose_synth``). Each row says which (``reused``)
and carries the synth's footprint figures. Cheap where an option changes few
recordings; the committed benchmark is never rewritten.

``python -m verify.benchmarks.chamber_synth_experiment --per-beat-floor OUT`` runs
the per-beat floor experiment; ``data/benchmarks/chamber_per_beat_floor.jsonl``
(session 12) is the rows of an equivalent run, whose ``.json`` says how it was made.
CHOICE: the committed rows must come from the engine in use; this module cannot
check that, so the committed log's commit is named in the output's metadata.
"""

from __future__ import annotations

import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "data" / "benchmarks" / "chamber.jsonl"
FIGURES = ("footprint_rel_noise_refit", "footprint_beat_rel_noise_refit", "footprint_beat_replay_rel_noise")


def same_recording(truth: dict, row: dict) -> bool:
    """Whether a synth's truth is the one a committed benchmark row was scored against (same seed implied)."""
    return (truth.get("parameters", {}) == (row.get("truth_parameters") or {})
            and truth["size_rel_noise"] == row["size_rel_noise"]
            and truth.get("operating_redraws", 0) == row.get("operating_redraws", 0)
            and bool(truth.get("footprint_enlarged", False)) == bool(row.get("footprint_enlarged", False)))


def experiment_case(row: dict, options: dict) -> dict:
    """One committed case under the synth ``options``: its committed row (reused) or a new one."""
    from verify.benchmarks.diagnose_chamber import case_row
    from verify.diagnose.bench_cases import diagnose_synth
    from verify.synth import synthesize

    eff, seed = row["effect"], int(row["seed"])
    syn = synthesize(eff, seed, float(row["duration_s"]), **options)
    figures = {k: syn.truth[k] for k in FIGURES if k in syn.truth}
    if same_recording(syn.truth, row):
        return dict(row, **figures, reused=True)
    return dict(case_row(diagnose_synth(syn, eff, seed)), reused=False)  # case_row has the figures


def run_experiment(options: dict, committed: list[dict], log: str | Path | None = None,
                   workers: int = 2) -> list[dict]:
    """Every committed row under ``options``, in the committed order. ``log`` gets each row as it is done
    (whole lines), and a run given an existing log resumes it."""
    return map_committed(experiment_case, committed, (options,), log, workers,
                         lambda r: "reused" if r["reused"] else f"re-run, named {r['named']}")


def map_committed(case_fn: Callable[..., dict], committed: list[dict], args: tuple = (),
                  log: str | Path | None = None, workers: int = 2,
                  describe: Callable[[dict], str] = lambda r: "done") -> list[dict]:
    """``case_fn(row, *args)`` for every committed row, on ``workers`` processes, in the committed order.
    ``log`` gets each new row as it is done (whole lines), and a run given an existing log resumes it
    (a bad line is an error naming the file and line: ``read_log``; a log it cannot write, before any case)."""
    from verify.benchmarks.case_log import append, open_log

    done = open_log(log, lambda r: (r["effect"], r["seed"]))
    todo = [r for r in committed if (r["effect"], r["seed"]) not in done]

    def keep(r: dict) -> None:
        done[(r["effect"], r["seed"])] = r
        print(f"  {r['effect']} {r['seed']}: {describe(r)}", file=sys.stderr, flush=True)
        append(log, r)

    if workers <= 1:
        for r in todo:
            keep(case_fn(r, *args))
    else:
        from verify.diagnose.bench_cases import worker_init

        with ProcessPoolExecutor(max_workers=workers, initializer=worker_init) as pool:
            for r in pool.map(case_fn, todo, *[[x] * len(todo) for x in args]):
                keep(r)
    return [done[(r["effect"], r["seed"])] for r in committed]


if __name__ == "__main__":
    import argparse

    from ref.atomic import write_json, write_text
    from ref.errors import KitError
    from verify.benchmarks.diagnose_chamber import read_log, score

    ap = argparse.ArgumentParser(description="the committed chamber cases re-synthesised with other synth options")
    ap.add_argument("out", help="rows (JSON lines); OUT with .json for the scores")
    ap.add_argument("--per-beat-floor", action="store_true", help="synthesize(..., per_beat_floor=True)")
    ap.add_argument("--beat-floor", action="store_true", help="synthesize(..., beat_floor=True)")
    ap.add_argument("--rows", default=str(COMMITTED), help="the committed rows to re-synthesise (a case log)")
    ap.add_argument("--log", help="a case log to resume")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    try:
        options = {k: True for k, on in (("per_beat_floor", a.per_beat_floor), ("beat_floor", a.beat_floor)) if on}
        rows = run_experiment(options, read_log(a.rows), a.log, a.workers)
    except (KitError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)  # bad input, as the compliance CLI exits
    write_text(a.out, "".join(json.dumps(r) + "\n" for r in rows))
    res = score(rows)
    res.pop("chamber_cases")
    res["reused"] = sum(r["reused"] for r in rows)
    write_json(str(Path(a.out).with_suffix(".json")), res)
    print(json.dumps(res, indent=1))
