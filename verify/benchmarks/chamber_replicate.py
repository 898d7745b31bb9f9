"""An independent replicate of the chamber benchmark: fresh recordings, the same engine, scored the same way.

The committed benchmark (``data/benchmarks/chamber.jsonl``) has been studied case by case since session 5:
its misses were analysed and rules were tried on them, so its figure is no longer a clean estimate of how the
diagnosis does on recordings it has never seen. The replicate draws ``--per-family`` new recordings of every
family and ``--none`` without an effect, by the benchmark's own design (``diagnose_chamber.benchmark_cases``)
from REPLICATE_SEED0, whose seeds no benchmark, calibration or experiment uses; it diagnoses them with
``diagnose_chamber.run_logged`` (each row appended to OUT as it finishes; a run given an existing OUT resumes
it) and prints ``diagnose_chamber.score`` with its 95 % intervals.

``python -m verify.benchmarks.chamber_replicate OUT [--per-family 1] [--none 5] [--duration 60] [--workers 2]``

Never: tune on it. Once committed (``data/benchmarks/chamber_replicate.jsonl``) it is a second benchmark of
the engine it was run on, scored beside the first in the report, not a training set.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "data" / "benchmarks" / "chamber_replicate.jsonl"
# the benchmark's seeds run from 100 to 8509, the chamber threshold's from 5000, chamber_tie_rules' fresh cases
# from 20000 (to 20601): these are none of them
REPLICATE_SEED0 = 30000


def replicate_cases(per_family: int = 1, n_none: int = 5) -> list[tuple[str, int]]:
    """(effect, seed) of the replicate's cases: the benchmark's design from REPLICATE_SEED0."""
    from verify.benchmarks.diagnose_chamber import benchmark_cases

    return benchmark_cases(per_family, n_none, REPLICATE_SEED0)


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json

    from ref.errors import KitError
    from verify.benchmarks.diagnose_chamber import run_logged, score

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="the case log (JSON lines) to append to, or to resume")
    ap.add_argument("--per-family", type=int, default=1)
    ap.add_argument("--none", type=int, default=5)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    for name, v, least in (("--per-family", a.per_family, 1), ("--none", a.none, 0), ("--workers", a.workers, 1)):
        if v < least:
            print(f"error: {name} must be at least {least}, got {v}", file=sys.stderr)
            return 2
    try:
        rows, resumed = run_logged(replicate_cases(a.per_family, a.none), a.duration, a.out, a.workers)
    except (KitError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    res = score(rows)
    res.pop("chamber_cases")
    res["chamber_cases_resumed"] = resumed
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
