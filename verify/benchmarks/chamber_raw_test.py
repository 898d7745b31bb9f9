"""The chamber samples' first names re-scored without the gated test's raw held-out condition, from the logs.

The gated naming test asks three things of a candidate (``engine.naming_route``): a profiled held-out
improvement above the threshold, a lower BIC, and a raw held-out error not worse by more than ``RAW_WORSE_Z``
standard errors (``engine.passes_raw_test``). A logged first-step ranking keeps all three per candidate, so
which first names the third condition decides follows from the rows, nothing run again: a candidate that passed
the threshold and the BIC but not the raw test (``vetoed``) is made significant, and the first name is taken as
the engine takes it (``chamber_tie_rules.first_key``: the best significant, the engine's tie rule among its
held-out ties). The 46 no-effect calibration records (``chamber_null_rankings.jsonl``) are re-scored the same way.

``python -m verify.benchmarks.chamber_raw_test [--max-z Z]`` prints, per committed sample, the right first names
with the condition and without it, the rows that change, and the no-effect records that would get a name.
``--max-z Z`` relaxes it only for candidates no more than Z standard errors worse.

Never: change what the engine names. Session 24 (docs/synth.md): without the condition the first seven samples
name 210/240 first where the engine names 208. It adds 1004, 51101 and 91701, loses 51000, and gives a name to no
no-effect record (not the 46, nor the samples' 40). The question was asked after reading 91701 and 1004. The
seventh and eighth replicates, drawn after it, change one row, channel_skew 112800, `unexplained` -> right: 261 ->
264 of 300 over all nine. Session 25: the ninth changes none, 287 -> 290 of 330 over all ten, one row gained and none
lost on the 90 effect records drawn after the question. Not adopted (``engine.passes_raw_test``, session 25).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Iterable

ROOT = Path(__file__).resolve().parents[2]
NULL_RANKINGS = ROOT / "data" / "benchmarks" / "chamber_null_rankings.jsonl"


def vetoed(cand: dict, gated_pct: float) -> bool:
    """Whether only the raw held-out test kept ``cand`` (a logged ranking row) from the gated name: not
    significant, and ``engine.only_raw_test_fails`` at the threshold ``gated_pct`` (the engine's
    ``vetoed_by_raw_test``, which rows logged before session 24 lack)."""
    from verify.diagnose.engine import only_raw_test_fails

    return not cand["significant"] and only_raw_test_fails(
        cand["heldout_improvement_pct"] / 100.0, cand["heldout_improvement_raw_pct"] / 100.0, cand["delta_bic"],
        gated_pct / 100.0, (cand.get("side_evidence") or {}).get("verdict"),
        cand.get("heldout_improvement_raw_se_pct", 0.0) / 100.0)


def relaxed(row: dict, gated_pct: float, max_z: float | None = None) -> dict:
    """``row`` with every vetoed candidate made significant (only those within ``max_z`` standard errors of a
    raw error not worse, when given); the row's other fields as logged."""
    out = []
    for c in row.get("ranking") or []:
        se = c.get("heldout_improvement_raw_se_pct", 0.0)
        if vetoed(c, gated_pct) and (max_z is None or c["heldout_improvement_raw_pct"] > -max_z * se):
            c = dict(c, significant=True)
        out.append(c)
    return dict(row, ranking=out)


def rescore(rows: Iterable[dict], gated_pct: float, max_z: float | None = None) -> tuple[list[dict], list[dict]]:
    """The rows re-scored without the raw condition (``chamber_tie_rules.rescored`` on the relaxed ranking) and
    the changes: effect, seed, the name as logged and as re-scored, and whether that is right."""
    from verify.benchmarks.chamber_tie_rules import rescored

    new, changed = [], []
    for r in rows:
        n = rescored(relaxed(r, gated_pct, max_z), "engine")
        n = r if n["named"] == r["named"] else dict(n, ranking=r["ranking"])
        new.append(n)
        if n is not r:
            changed.append({"effect": r["effect"], "seed": r["seed"], "was": r["named"], "now": n["named"],
                            "right": bool(n["correct"])})
    return new, changed


def null_names(records: Iterable[dict], gated_pct: float, max_z: float | None = None) -> list[int]:
    """Seeds of the no-effect records on which a candidate would be significant once relaxed."""
    return [r["seed"] for r in records
            if any(c["significant"] for c in relaxed(r, gated_pct, max_z)["ranking"] or [])]


def report(max_z: float | None = None) -> dict:
    from verify.benchmarks.chamber_replicate import SAMPLE_LOGS
    from verify.benchmarks.diagnose_chamber import read_log
    from verify.diagnose.engine import load_threshold
    from verify.diagnose.nominal.chamber import Chamber

    gated_pct = 100.0 * load_threshold(Chamber())["heldout_improvement"]
    samples, changed_all = {}, []
    right = {"as_logged": 0, "without_raw_test": 0, "of": 0}
    for stem, path in SAMPLE_LOGS.items():
        rows = read_log(path)
        new, changed = rescore(rows, gated_pct, max_z)
        eff = [(o, n) for o, n in zip(rows, new) if o["effect"] != "none"]
        s = {"as_logged": sum(o["correct"] for o, _ in eff), "without_raw_test": sum(n["correct"] for _, n in eff),
             "of": len(eff)}
        samples[stem] = s
        for k in right:
            right[k] += s[k]
        changed_all += [dict(c, sample=stem) for c in changed]
    nulls = read_log(NULL_RANKINGS, ("seed", "ranking"))
    return {"gated_threshold_pct": gated_pct, "max_z": max_z, "samples": samples, "pooled": right,
            "changed": changed_all, "null_records": len(nulls),
            "null_records_named": null_names(nulls, gated_pct, max_z)}


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-z", type=float, default=None,
                    help="relax the raw test only for candidates at most this many standard errors worse")
    a = ap.parse_args(argv)
    if a.max_z is not None and not a.max_z >= 0.0:
        print(f"error: --max-z must be 0 or more, got {a.max_z}", file=sys.stderr)
        return 2
    print(json.dumps(report(a.max_z), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
