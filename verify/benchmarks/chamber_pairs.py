"""The forward search on recordings with TWO concealed effects: are both named, and is nothing else?

Every case of the committed benchmark plants one effect, so it scores the first name and never the forward
search's later steps, which the issue asks to name further significant families in order. This runs the
chamber diagnosis on ``verify.synth.synthesize_pair`` recordings: two different families, drawn at random
(PAIR_SEED0's stream), each sized as the benchmark sizes one, both planted at one operating point. A case is
scored on its named families: both planted ones named (in either order), the first name a planted one, and
any name that is neither (a false one).

``python -m verify.benchmarks.chamber_pairs OUT [--n 12] [--duration 60] [--workers 2]``: each case appended
to OUT (JSON lines) as it finishes; a run given an existing OUT resumes it. ``--score OUT`` scores a log.
Seeds PAIR_SEED0+ (70000), which no benchmark, replicate, calibration or experiment uses.
Never: tune on it (it is the later steps' test, as the replicates are the first step's).
"""

from __future__ import annotations

import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Sequence

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "data" / "benchmarks" / "chamber_pairs.jsonl"
PAIR_SEED0 = 70000


def pair_cases(n: int, seed0: int = PAIR_SEED0) -> list[tuple[str, str, int]]:
    """(first, second, seed) of ``n`` cases: two different families drawn uniformly, in drawn order."""
    import numpy as np

    from verify.synth import FAMILIES

    fams = list(FAMILIES)
    rng = np.random.default_rng(seed0)
    out = []
    for i in range(n):
        a, b = rng.choice(len(fams), size=2, replace=False)
        out.append((fams[int(a)], fams[int(b)], seed0 + i))
    return out


def diagnose_pair(first: str, second: str, seed: int, duration_s: float) -> dict:
    """Synthesise one two-effect recording and diagnose it: the scored row (``pair_row``)."""
    from ref.recording import Recording
    from verify.diagnose.engine import diagnose
    from verify.diagnose.nominal.chamber import Chamber
    from verify.synth import synthesize_pair

    syn = synthesize_pair(first, second, seed, duration_s)
    d = diagnose(Recording(syn.recording, syn.sidecar, f"synth-{first}+{second}-{seed}"), Chamber())
    steps = [{"step": s["step"], "added": s["added"],
              "heldout_improvement_pct": 100.0 * s["heldout_improvement"] if s.get("added") else None}
             for s in d.steps]
    return pair_row(syn.truth, d.effect, list(d.effects), d.parameters["final"], steps, d.timing_s, duration_s)


def pair_row(truth: dict, effect: str, effects: Sequence[str], final: dict, steps: list, timing_s: float,
             duration_s: float) -> dict:
    """A case's row: what was planted (each with its size and whether the diagnosis's final fit has its
    parameter within 20 %), what was named, and the case's scores."""
    from types import SimpleNamespace

    from verify.benchmarks.diagnose_chamber import _param_ok

    diag = SimpleNamespace(parameters={"final": final})  # what _param_ok reads of a diagnosis
    planted = truth["effects"]
    named = [e for e in effects if e != "unexplained"]
    per = []
    for p in truth["planted"]:
        one = {"effect": p["effect"], "parameters": p["parameters"]}
        per.append({"effect": p["effect"], "parameters": p["parameters"], "size_rel_noise": p["size_rel_noise"],
                    "footprint_rel_noise_refit": p.get("footprint_rel_noise_refit"),
                    "named": p["effect"] in named, "param_ok": _param_ok(diag, one) if p["effect"] in named else None})
    return {"seed": truth["seed"], "planted": planted, "duration_s": duration_s, "effect": effect,
            "effects": list(effects), "both_named": all(e in named for e in planted),
            "first_planted": effect in planted, "false_names": [e for e in named if e not in planted],
            "per_effect": per, "steps": steps, "sized": truth.get("sized"), "timing_s": timing_s}


def score(rows: Sequence[dict]) -> dict:
    """The pair figures, each k/n with its 95 % Wilson interval."""
    from verify.benchmarks.diagnose_chamber import wilson_ci95

    def frac(k: int, n: int) -> dict:
        return {"k": k, "n": n, "fraction": k / n if n else None, "ci95": wilson_ci95(k, n)}

    n = len(rows)
    per = [p for r in rows for p in r["per_effect"]]
    named = [p for p in per if p["named"]]
    return {"chamber_pairs_cases": n,
            "chamber_pairs_both_named": frac(sum(r["both_named"] for r in rows), n),
            "chamber_pairs_first_planted": frac(sum(r["first_planted"] for r in rows), n),
            "chamber_pairs_effects_named": frac(len(named), len(per)),
            "chamber_pairs_with_false_name": frac(sum(bool(r["false_names"]) for r in rows), n),
            "chamber_pairs_param_within_20pct": frac(sum(bool(p["param_ok"]) for p in named), len(named))}


PAIR_KEYS = ("seed", "planted", "both_named", "per_effect", "duration_s")


def read_log(path: str | os.PathLike) -> list[dict]:
    """The rows of a pair log; a line that is not a row is an error naming the file and line."""
    from verify.benchmarks.diagnose_chamber import read_log as read_rows

    return read_rows(path, PAIR_KEYS)


def run_logged(cases: Sequence[tuple[str, str, int]], duration_s: float, log: str, workers: int) -> list[dict]:
    """The rows of ``cases``: those ``log`` holds at the same duration are taken from it, the others diagnosed on
    ``workers`` processes and appended to it whole as each finishes."""
    from verify.benchmarks.case_log import append, open_log
    from verify.diagnose.bench_cases import worker_init

    done = open_log(log, lambda r: r["seed"], PAIR_KEYS, accept=lambda r: r["duration_s"] == duration_s)
    todo = [c for c in cases if c[2] not in done]
    rows = [done[c[2]] for c in cases if c[2] in done]
    with ProcessPoolExecutor(max_workers=max(1, min(workers, len(todo) or 1)), initializer=worker_init) as pool:
        futs = [pool.submit(diagnose_pair, a, b, s, duration_s) for a, b, s in todo]
        for f in futs:
            rows.append(f.result())
            r = rows[-1]
            print(f"  pair {'+'.join(r['planted'])} seed {r['seed']}: named {r['effects']} ({r['timing_s']:.0f} s)",
                  file=sys.stderr, flush=True)
            append(log, r)
    return rows


def main(argv: list[str] | None = None) -> int:
    import argparse

    from ref.errors import KitError

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", help="the case log (JSON lines) to append to, or to resume")
    ap.add_argument("--n", type=int, default=12)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--score", metavar="LOG", help="score a log and run nothing")
    a = ap.parse_args(argv)
    try:
        if a.score:
            rows = read_log(a.score)
        elif a.out is None:
            print("error: give OUT (the log to write) or --score LOG", file=sys.stderr)
            return 2
        else:
            for name, v in (("--n", a.n), ("--workers", a.workers)):
                if v < 1:
                    print(f"error: {name} must be at least 1, got {v}", file=sys.stderr)
                    return 2
            rows = run_logged(pair_cases(a.n), a.duration, a.out, a.workers)
    except (KitError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(score(rows), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
