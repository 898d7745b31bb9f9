"""How often the diagnosis's 95 % bounds hold the truth: committed chamber cases synthesised and diagnosed again.

A diagnosis states a 95 % interval for the parameter of each family it names and a 95 % bound for each it does
not (``verify.diagnose.limits``). Both come from the fit's Jacobian and leave out any bias of the nominal, so they
are honest only if they hold the truth about 95 % of the time. The committed case logs do not keep the sigmas,
so each case is synthesised again (checked to be the committed recording), diagnosed on the engine as it is, and
its planted family's statement is held against the truth:

- named (first and right, or at a later step): the named parameter's two-sided interval (value +- 1.96 sigma);
- planted but not named (answered ``none`` or another family): the bound on the planted family's own hypothesis,
  from the last forward-search step that fitted it (``limits``); none when it was dropped as tied with a named one;
- no effect planted: every two-sided bound should hold 0 (a one-sided one always does).

``python -m verify.benchmarks.chamber_limits OUT [--sample NAME ...] [--misses] [--workers 2]`` appends each row to
OUT as it is done (an existing OUT is resumed) and prints the scores; ``--score OUT`` only scores.
Never: change a verdict, a threshold or a committed log.
"""

from __future__ import annotations

import sys
from pathlib import Path

from verify.benchmarks.chamber_replicate import SAMPLE_LOGS as SAMPLES
from verify.benchmarks.chamber_synth_experiment import map_committed, same_recording


def _param(nominal, data, key: str, name: str):
    from verify.diagnose.base import augmentation_classes

    for cls in augmentation_classes():
        for a in cls.variants(nominal):
            if a.key == key:
                return next(p for p in a.parameters(nominal, data) if p.name == name)
    raise KeyError(key)


def statement(diag, truth: dict, nominal, data) -> dict:
    """What one diagnosis states about its planted effect, and whether that holds the truth."""
    from verify.benchmarks.diagnose_chamber import planted_hypothesis
    from verify.diagnose.limits import bound_95, holds

    if truth["effect"] == "none":
        two = [(b["key"], n, v) for b in diag.limits for n, v in b["parameters"].items() if not v["one_sided"]]
        return {"kind": "none", "two_sided": len(two),
                "hold_zero": sum(bool(holds(v, 0.0)) for _k, _n, v in two),
                "miss_zero": [f"{k}.{n}" for k, n, v in two if holds(v, 0.0) is False]}
    key, name, true = planted_hypothesis(truth)
    true = float(true)
    named = diag.parameters["named_keys"]
    if key in named:  # its interval from the final model, whatever step named it
        fit = diag.parameters["final"][f"{key}.{name}"]
        b = bound_95(fit["value"], fit["sigma"], _param(nominal, data, key, name), two_sided=True)
        kind = "named" if named[0] == key else "named_later"
    else:
        row = next((r for r in diag.limits if r["key"] == key), None)
        if row is None or name not in row["parameters"]:
            return {"kind": "tied_with_named" if row is None else "no_parameter", "key": key, "true": true,
                    "holds": None}
        b, kind = row["parameters"][name], ("bound_step%d" % row["step"])
    return {"kind": kind, "key": key, "parameter": name, "true": true, "value": b["value"], "sigma": b["sigma"],
            "lower_95": b["lower_95"], "upper_95": b["upper_95"], "one_sided": b["one_sided"],
            "holds": holds(b, true)}


def limits_case(row: dict) -> dict:
    """One committed case again: its first name now and as logged, and its statement about the truth."""
    from ref.errors import KitError
    from ref.recording import Recording
    from verify.diagnose.engine import Engine
    from verify.diagnose.nominal.chamber import Chamber
    from verify.synth import synthesize

    eff, seed = row["effect"], int(row["seed"])
    syn = synthesize(eff, seed, float(row["duration_s"]))
    if eff != "none" and not same_recording(syn.truth, row):
        raise KitError(f"{eff} seed {seed} does not synthesise the committed recording: the synth has changed "
                       "since the log was written", field="seed")
    nominal = Chamber()
    data = nominal.prepare(Recording(syn.recording, syn.sidecar, f"synth-{eff}-{seed}"))
    diag = Engine(nominal, data).run()
    return {"effect": eff, "seed": seed, "duration_s": float(row["duration_s"]), "named": diag.effect,
            "named_logged": row["named"], "reproduced": diag.effect == row["named"],
            "correct": diag.effect == eff, "size_rel_noise": row.get("size_rel_noise"), "param_ok": None,
            "statement": statement(diag, syn.truth, nominal, data)}


def score(rows: list[dict]) -> dict:
    """How often the statements held: per kind, with the cases where they did not."""
    out: dict = {"cases": len(rows), "reproduced": sum(r["reproduced"] for r in rows)}
    eff = [r for r in rows if r["statement"]["kind"] != "none"]
    for label, pick in (("named_interval", lambda s: s["kind"].startswith("named")),
                        ("bound_not_named", lambda s: s["kind"].startswith("bound_"))):
        sel = [r for r in eff if pick(r["statement"]) and r["statement"]["holds"] is not None]
        out[label] = {"held": sum(r["statement"]["holds"] for r in sel), "of": len(sel),
                      "failed": [f"{r['effect']} {r['seed']}" for r in sel if not r["statement"]["holds"]]}
    out["no_bound"] = [f"{r['effect']} {r['seed']} ({r['statement']['kind']})" for r in eff
                       if r["statement"]["holds"] is None]
    nulls = [r["statement"] for r in rows if r["statement"]["kind"] == "none"]
    out["none_two_sided_hold_zero"] = {"held": sum(s["hold_zero"] for s in nulls),
                                       "of": sum(s["two_sided"] for s in nulls),
                                       "failed": sorted({m for s in nulls for m in s["miss_zero"]})}
    return out


def select(rows: list[dict], misses: bool) -> list[dict]:
    """The rows to run: all, or only the effect cases not named right (``--misses``)."""
    return [r for r in rows if not misses or (r["effect"] != "none" and r["named"] != r["effect"])]


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json

    from ref.errors import KitError
    from verify.benchmarks.diagnose_chamber import read_log

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="the case log (JSON lines) to append to, or to resume")
    ap.add_argument("--sample", action="append", choices=sorted(SAMPLES),
                    help="a committed sample to run (repeatable; default: all four)")
    ap.add_argument("--misses", action="store_true", help="only its effect cases not named right")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--score", action="store_true", help="only score OUT")
    a = ap.parse_args(argv)
    if a.workers < 1:
        print(f"error: --workers must be at least 1, got {a.workers}", file=sys.stderr)
        return 2
    keys = ("effect", "seed", "named", "statement")
    try:
        if a.score:
            rows = read_log(a.out, keys)
        else:
            cases = [r for s in (a.sample or sorted(SAMPLES)) for r in select(read_log(SAMPLES[s]), a.misses)]
            rows = map_committed(limits_case, cases, (), a.out, a.workers,
                                 lambda r: f"named {r['named']}, {r['statement']['kind']} holds "
                                           f"{r['statement'].get('holds')}")
    except (KitError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(score(rows), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
