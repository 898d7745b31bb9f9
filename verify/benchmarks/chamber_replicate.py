"""An independent replicate of the chamber benchmark: fresh recordings, the same engine, scored the same way.

The committed benchmark (``data/benchmarks/chamber.jsonl``) has been studied case by case since session 5:
its misses were analysed and rules were tried on them, so its figure is no longer a clean estimate of how the
diagnosis does on recordings it has never seen. The replicate draws ``--per-family`` new recordings of every
family and ``--none`` without an effect, by the benchmark's own design (``diagnose_chamber.benchmark_cases``)
from REPLICATE_SEED0, whose seeds no benchmark, calibration or experiment uses; it diagnoses them with
``diagnose_chamber.run_logged`` (each row appended to OUT as it finishes; a run given an existing OUT resumes
it) and prints ``diagnose_chamber.score`` with its 95 % intervals.

``python -m verify.benchmarks.chamber_replicate OUT [--per-family 1] [--none 5] [--duration 60] [--workers 2]
[--seed0 30000]``; ``--seed0 40000`` (SECOND_SEED0) draws the second replicate
(``data/benchmarks/chamber_replicate2.jsonl``), ``--seed0 50000`` (THIRD_SEED0) the third
(``chamber_replicate3.jsonl``), ``--seed0 80000`` (FOURTH_SEED0) the fourth (``chamber_replicate4.jsonl``),
``--seed0 90000`` (FIFTH_SEED0) the fifth (``chamber_replicate5.jsonl``), ``--seed0 100000`` (SIXTH_SEED0) the
sixth (``chamber_replicate6.jsonl``), ``--seed0 110000`` (SEVENTH_SEED0) the seventh (``chamber_replicate7.jsonl``),
``--seed0 120000`` (EIGHTH_SEED0) the eighth (``chamber_replicate8.jsonl``), ``--seed0 130000`` (NINTH_SEED0) the
ninth (``chamber_replicate9.jsonl``), ``--seed0 150000`` (TENTH_SEED0) the tenth (``chamber_replicate10.jsonl``;
140000+ holds chamber_tie_rules' gain-on-w cases).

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


# a second replicate, drawn when the first had been read case by case (session 17): its own origin
SECOND_SEED0 = 40000
# a third, drawn after the thresholds were calibrated on 46 no-effect records (session 20): the first sample
# run whole on the engine and thresholds it is scored with
THIRD_SEED0 = 50000
# a fourth, drawn in session 22 to judge a naming route built from the misses of the other samples: it was run
# on the engine before that route, so both can be scored on it from its logged rankings
FOURTH_SEED0 = 80000
# a fifth, drawn in session 23 after the raw-evidence route dropped its BIC condition: run whole on that engine
FIFTH_SEED0 = 90000
# a sixth, drawn in session 24 with no change to the engine since the fifth: more of the same estimate
SIXTH_SEED0 = 100000
# a seventh, drawn in session 24 after the raw condition's question (verify.benchmarks.chamber_raw_test) was
# asked: the first sample to ask it of rows no one had read (its rows do not log vetoed_by_raw_test yet)
SEVENTH_SEED0 = 110000
# an eighth, drawn in session 24 right after the seventh, the first whose rows log vetoed_by_raw_test and
# nominal_shift
EIGHTH_SEED0 = 120000
# a ninth, drawn in session 25 with nothing changed in what the engine names since the sixth (the session added
# bench checks to a tie's report only)
NINTH_SEED0 = 130000
# a tenth, drawn in session 26 on the same engine (140000+ holds chamber_tie_rules' gain-on-w cases)
TENTH_SEED0 = 150000
# every replicate's origin, in the order drawn
ORIGINS = (REPLICATE_SEED0, SECOND_SEED0, THIRD_SEED0, FOURTH_SEED0, FIFTH_SEED0, SIXTH_SEED0, SEVENTH_SEED0,
           EIGHTH_SEED0, NINTH_SEED0, TENTH_SEED0)
# every committed one-effect sample, by its log's stem: the benchmark and the replicates in the order they were drawn
SAMPLE_LOGS = {stem: ROOT / "data" / "benchmarks" / f"{stem}.jsonl"
               for stem in ("chamber", "chamber_replicate", "chamber_replicate2", "chamber_replicate3",
                            "chamber_replicate4", "chamber_replicate5", "chamber_replicate6",
                            "chamber_replicate7", "chamber_replicate8", "chamber_replicate9",
                            "chamber_replicate10")}


def replicate_cases(per_family: int = 1, n_none: int = 5, seed0: int = REPLICATE_SEED0) -> list[tuple[str, int]]:
    """(effect, seed) of the replicate's cases: the benchmark's design from ``seed0``."""
    from verify.benchmarks.diagnose_chamber import benchmark_cases

    return benchmark_cases(per_family, n_none, seed0)


def seeds_in_use(seed0: int) -> set[int]:
    """The seeds of every other run (the benchmark, the chamber thresholds' calibrations, chamber_tie_rules'
    fresh and gain-on-w cases, and the replicates of the other origins at their largest committed design): a replicate from
    ``seed0`` must use none of them. (chamber_pairs' seeds are kept apart from these by its own test.)"""
    from verify.benchmarks.chamber_tie_rules import W_GAIN_CASES, fresh_cases
    from verify.benchmarks.diagnose_chamber import benchmark_cases
    from verify.diagnose.calibrate_chamber import LATER_SEED0
    from verify.diagnose.calibrate_chamber import SEED0 as CAL_SEED0

    used = ({s for _, s in benchmark_cases(5, 10)} | set(range(CAL_SEED0, CAL_SEED0 + 100))
            | set(range(LATER_SEED0, LATER_SEED0 + 100))
            | {s for _, s in fresh_cases(10)} | {s for _, s in W_GAIN_CASES})
    for other in ORIGINS:
        if other != seed0:
            used |= {s for _, s in replicate_cases(2, 5, other)}
    return used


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
    ap.add_argument("--seed0", type=int, default=REPLICATE_SEED0,
                    help=f"the seed origin ({', '.join(map(str, ORIGINS))}: the committed replicates, first to "
                         "last)")
    a = ap.parse_args(argv)
    for name, v, least in (("--per-family", a.per_family, 1), ("--none", a.none, 0), ("--workers", a.workers, 1)):
        if v < least:
            print(f"error: {name} must be at least {least}, got {v}", file=sys.stderr)
            return 2
    cases = replicate_cases(a.per_family, a.none, a.seed0)
    clash = sorted({s for _, s in cases} & seeds_in_use(a.seed0))
    if clash:
        print(f"error: --seed0 {a.seed0}: seeds another run uses, first {clash[0]} ({len(clash)} in all)",
              file=sys.stderr)
        return 2
    try:
        rows, resumed = run_logged(cases, a.duration, a.out, a.workers)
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
