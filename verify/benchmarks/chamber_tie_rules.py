"""The chamber benchmark's first names re-scored under another rule for tied hypotheses, from the logged rankings.

Among the significant hypotheses the held-out beats cannot tell apart, the engine names one
(``engine.pick_among_tied``). A benchmark row's compact first-step ranking keeps every candidate's tests,
aliases, side evidence and fitted values. So the first name under another tie rule follows from the row,
with nothing run again, through the engine's own function. ``rule="engine"`` gives back every committed
row's name (a test holds it to that). ``param_ok`` of a case the rule changes is judged on the first-step
fitted value, which is an approximation: the benchmark judges the final fit's value.

``python -m verify.benchmarks.chamber_tie_rules --rule lowest_bic [ROWS]`` prints the scores and the cases that
change. ``--fresh OUT`` first diagnoses new cases of the families that tie on the committed benchmark
(``TIE_FAMILIES``, seeds from ``FRESH_SEED0``, which no benchmark or calibration uses), logs their rows to OUT and
re-scores those: a check of a rule on records it was not chosen on. Never: change what the engine names. A rule
is adopted by changing ``Engine.run`` and re-running the benchmark.

Session 13: ``lowest_bic`` names two more committed cases right and none wrong, is neutral on 14 fresh cases
(``data/benchmarks/chamber_tie_fresh.jsonl``), and drops the lumped benchmark from 0.80 to 0.633 (docs/synth.md):
not adopted.

Session 25: ``--w-gain OUT`` diagnoses W_GAIN_CASES, six fresh records of a gain on ``w_mm`` (seeds whose drawn
channel is w_mm) and six of trapped_air, a pair whose ties the engine always names trapped_air in. In the samples'
23 significant ties of the two the planted one led on the held-out beats in 19, where the engine's rule is right in
18; in the 8 ties of these 12 it leads in 5 and the rule is right in 6. So no rule is built on the held-out order
(``data/benchmarks/chamber_tie_w_gain.jsonl``, docs/synth.md).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Sequence

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "data" / "benchmarks" / "chamber.jsonl"
# the families with a first-step tie on the committed benchmark (session 13)
TIE_FAMILIES = ("sensor_lag", "channel_skew", "sensor_gain_offset", "trapped_air", "fluid_inertance",
                "membrane_viscoelasticity", "supply_droop")
FRESH_SEED0 = 20000
# session 25's fresh gain-on-w and trapped_air records (``--w-gain``): the gain's seeds are the first from 140000
# whose drawn channel is w_mm
W_GAIN_CASES = (tuple(("sensor_gain_offset", s) for s in (140002, 140005, 140006, 140007, 140009, 140015))
                + tuple(("trapped_air", s) for s in range(140500, 140506)))


def fresh_cases(n_per_family: int = 2) -> list[tuple[str, int]]:
    """New benchmark-style cases of TIE_FAMILIES: seeds FRESH_SEED0 + 100 i + k (``--fresh``)."""
    return [(f, FRESH_SEED0 + 100 * i + k) for i, f in enumerate(TIE_FAMILIES) for k in range(n_per_family)]


def fresh_rows(out: str, cases: Sequence[tuple[str, int]], duration_s: float = 60.0,
               workers: int = 2) -> list[dict]:
    """The rows of ``cases``, each appended to ``out`` as it is done; a run given an existing ``out`` resumes it
    (``diagnose_chamber.run_logged``)."""
    from verify.benchmarks.diagnose_chamber import run_logged

    return run_logged(list(cases), duration_s, out, workers)[0]


def first_key(row: dict, rule: str) -> str | None:
    """The hypothesis key named first under ``rule``, or None where nothing passed the tests (the row's own
    verdict stands: ``none`` or ``unexplained``)."""
    from verify.diagnose.engine import pick_among_tied

    sig = [x for x in row.get("ranking") or [] if x["significant"]]
    if not sig:
        return None
    by_key = {x["key"]: x for x in sig}
    tied = [sig[0]["key"]] + [k for k in sig[0]["aliases"] if k in by_key]
    return pick_among_tied(tied, by_key, rule)[0] if len(tied) > 1 else tied[0]


def rescored(row: dict, rule: str) -> dict:
    """``row`` with its first name (``named``, ``correct``, ``param_ok``) under ``rule``; unchanged where the
    rule names what the engine named."""
    key = first_key(row, rule)
    named = row["named"] if key is None else key.split("[")[0]
    if named == row["named"]:
        return row
    ok = named == row["effect"]
    return dict(row, named=named, correct=ok, param_ok=_first_step_param_ok(row, key) if ok else None)


def _first_step_param_ok(row: dict, key: str) -> bool | None:
    """The benchmark's own parameter judgement (``diagnose_chamber._param_ok``) on ``key``'s first-step fit."""
    from types import SimpleNamespace

    from verify.benchmarks.diagnose_chamber import _param_ok

    fitted = next(x for x in row["ranking"] if x["key"] == key)["parameters"]
    diag = SimpleNamespace(parameters={"final": {f"{key}.{p}": {"value": v} for p, v in fitted.items()}})
    return _param_ok(diag, {"effect": row["effect"], "parameters": row["truth_parameters"]})


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json

    from ref.errors import KitError
    from verify.benchmarks.diagnose_chamber import read_log, score

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rows", nargs="?", default=str(COMMITTED))
    ap.add_argument("--rule", default="lowest_bic", choices=("engine", "lowest_bic"))
    ap.add_argument("--fresh", metavar="OUT", help="diagnose new cases of the tying families into OUT, then "
                                                    "re-score those instead of ROWS")
    ap.add_argument("--w-gain", metavar="OUT", help="diagnose W_GAIN_CASES (a gain on w_mm, trapped_air) into OUT, "
                                                     "then re-score those instead of ROWS")
    a = ap.parse_args(argv)
    try:
        if a.fresh:
            rows = fresh_rows(a.fresh, fresh_cases())
        elif a.w_gain:
            rows = fresh_rows(a.w_gain, W_GAIN_CASES)
        else:
            rows = read_log(a.rows)
    except (KitError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    new = [rescored(r, a.rule) for r in rows]
    keys = ("chamber_family_accuracy", "chamber_none_accuracy", "chamber_param_within_20pct")
    before, after = score(rows), score(new)
    changed = [{"effect": r["effect"], "seed": r["seed"], "was": o["named"], "now": r["named"]}
               for o, r in zip(rows, new) if r is not o]
    print(json.dumps({"rule": a.rule, "as_logged": {k: before[k] for k in keys},
                      "rescored": {k: after[k] for k in keys}, "changed": changed}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
