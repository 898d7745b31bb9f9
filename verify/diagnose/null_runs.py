"""What the naming tests let through on a recording without any effect: the statistic both threshold
calibrations (``calibrate`` for the Windkessel, ``calibrate_chamber`` for the chamber) set their held-out
threshold on.

CHOICE: the threshold is set on the candidates the other tests would let through (a lower BIC and a raw
held-out error not worse beyond its standard error, the side evidence included): it is the last test between
them and a name, so it must stop what they let through on records without an effect, not what they already
stop. The largest improvement of any family is kept beside it, for the record. The held-out-alone threshold
(``engine.passes_alone``; the chamber's calibration only) is set the same way on what its own raw test lets
through, whatever the BIC (``alone_threshold``).
Never: run at diagnosis time.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from verify.diagnose.base import Diagnosis
from verify.diagnose.engine import passes_naming_tests, passes_raw_evidence, passes_raw_test, raw_lower_bound


def would_pass_other_tests(row: dict) -> bool:
    """A ranking row's candidate passes the naming tests other than the threshold (``engine.passes_naming_tests``
    with no threshold, the row's side evidence included)."""
    return passes_naming_tests(row["heldout_improvement_pct"], row["heldout_improvement_raw_pct"], row["delta_bic"],
                               -np.inf, (row.get("side_evidence") or {}).get("verdict"),
                               row.get("heldout_improvement_raw_se_pct", 0.0))


def would_pass_alone(row: dict) -> bool:
    """A ranking row's candidate passes what stands beside the held-out-alone threshold (``engine.passes_alone``):
    a raw held-out error not worse, and no contradicting side evidence; the BIC is not asked."""
    return ((row.get("side_evidence") or {}).get("verdict") != "contradicted"
            and passes_raw_test(row["heldout_improvement_raw_pct"], row.get("heldout_improvement_raw_se_pct", 0.0)))


def would_pass_raw_evidence(row: dict) -> bool:
    """A ranking row's candidate passes what stands beside the raw-evidence threshold
    (``engine.passes_raw_evidence`` with no threshold): a positive profiled improvement and no contradicting
    side evidence."""
    return ((row.get("side_evidence") or {}).get("verdict") != "contradicted"
            and passes_raw_evidence(row["heldout_improvement_pct"], row["heldout_improvement_raw_pct"], -np.inf,
                                    row.get("heldout_improvement_raw_se_pct", 0.0)))


def null_row(seed: int, d: Diagnosis, n_candidates: int) -> dict:
    """One no-effect record's first-step statistics, from an engine run with infinite thresholds:
    the best family by held-out improvement, the best of those that pass the other tests, and the best of
    those the held-out-alone test's raw test lets through (fractions)."""
    return {"seed": seed, **best_of(d.ranking[:n_candidates])}


def later_row(seed: int, effect: str, d: Diagnosis) -> dict | None:
    """One record's second-step statistics (``null_row``'s, of the forward search's second step), where the
    record holds exactly one effect, ``effect``, and the first step named it: every second name is then false.
    From an engine run with the first step's thresholds and infinite later ones; None where the first step
    named another family or nothing (its second step is no test of a false second name)."""
    steps = d.steps
    if (len(steps) < 2 or steps[0]["added"] is None or steps[0]["added"].split("[")[0] != effect
            or not steps[1]["ranking"]):
        return None
    return {"seed": seed, "effect": effect, "first": steps[0]["added"],
            **best_of(steps[1]["ranking"], raw_evidence=False)}  # a later step has no raw-evidence test


def best_of(ranked: Sequence[dict], raw_evidence: bool = True) -> dict:
    """A ranking's best family by held-out improvement, and the best of those that pass the other naming tests
    (gated) and the raw test (alone): the statistics a threshold is calibrated on (fractions). With
    ``raw_evidence``, also the largest raw lower bound of a family the raw-evidence route's other tests let
    through (``would_pass_raw_evidence``; None where none does)."""
    best = max(ranked, key=lambda r: r["heldout_improvement_pct"])
    out = {"best_family": best["key"], "best_improvement": best["heldout_improvement_pct"] / 100}
    for tag, test in (("gated", would_pass_other_tests), ("alone", would_pass_alone)):
        kept = [r for r in ranked if test(r)]
        top = max(kept, key=lambda r: r["heldout_improvement_pct"]) if kept else None
        out[f"best_{tag}_family"] = top["key"] if top else None
        out[f"best_{tag}_improvement"] = top["heldout_improvement_pct"] / 100 if top else 0.0
    if not raw_evidence:
        return out
    # the raw-evidence route's statistic is the raw improvement's lower bound, not the profiled improvement
    lows = [(raw_lower_bound(r["heldout_improvement_raw_pct"], r.get("heldout_improvement_raw_se_pct", 0.0)) / 100,
             r["key"]) for r in ranked if would_pass_raw_evidence(r)]
    low, fam = max(lows) if lows else (None, None)
    out.update(best_raw_evidence_family=fam, best_raw_evidence_lower_bound=low)
    return out


def gated_threshold(rows: Sequence[dict], floor: float, margin: float) -> float:
    """``margin`` x the largest improvement a family that passed the other tests bought, and at least ``floor``."""
    return max(floor, margin * max((r["best_gated_improvement"] for r in rows), default=0.0))


def alone_threshold(rows: Sequence[dict], floor: float, margin: float) -> float:
    """The held-out-alone threshold (``engine.passes_alone``): ``margin`` x the largest improvement a family the
    raw test let through bought, whatever its BIC, and never below the gated threshold."""
    return max(gated_threshold(rows, floor, margin),
               margin * max((r["best_alone_improvement"] for r in rows), default=0.0))


def alone_summary(rows: Sequence[dict], floor: float, margin: float) -> str:
    """The held-out-alone threshold's sentence for a calibration's ``how``."""
    best = max(rows, key=lambda r: r["best_alone_improvement"])
    return (f"Without the BIC: the largest held-out improvement a family the raw test let through bought was "
            f"{100 * best['best_alone_improvement']:.2f} % ({best['best_alone_family']}, seed {best['seed']}); "
            f"held-out-alone threshold = max(the first, {margin:g} x that) = "
            f"{100 * alone_threshold(rows, floor, margin):.2f} %.")


def raw_evidence_threshold(rows: Sequence[dict], floor: float, margin: float) -> float:
    """The raw-evidence threshold (``engine.passes_raw_evidence``): ``margin`` x the largest lower bound of the raw
    held-out improvement of a family that passed the route's other tests (``would_pass_raw_evidence``), and at
    least ``floor``. A ValueError where a row lacks the statistic: it was calibrated before the route
    (``calibrate_chamber --raw-evidence`` adds it from the committed rankings)."""
    missing = [r["seed"] for r in rows if "best_raw_evidence_lower_bound" not in r]
    if missing:
        raise ValueError(f"null runs without the raw-evidence statistic, first seed {missing[0]}")
    lows = [r["best_raw_evidence_lower_bound"] for r in rows if r["best_raw_evidence_lower_bound"] is not None]
    return max(floor, margin * max(lows, default=0.0))


def raw_evidence_summary(rows: Sequence[dict], floor: float, margin: float) -> str:
    """The raw-evidence threshold's sentence for a calibration's ``how_raw_evidence``."""
    kept = [r for r in rows if r["best_raw_evidence_family"] is not None]
    top = max(kept, key=lambda r: r["best_raw_evidence_lower_bound"]) if kept else None
    best = (f"{100 * top['best_raw_evidence_lower_bound']:+.2f} % ({top['best_raw_evidence_family']}, seed "
            f"{top['seed']}; {len(kept)} of {len(rows)} records had such a family)" if top else
            f"none (no family of the {len(rows)} records had one)")
    return (f"Raw evidence (first step only): the largest lower bound of the raw held-out improvement of a family "
            f"with a positive held-out improvement, whatever its BIC, was {best}; "
            f"raw-evidence threshold = max({floor:.0%}, {margin:g} x that) = "
            f"{100 * raw_evidence_threshold(rows, floor, margin):.2f} %.")


def null_summary(rows: Sequence[dict], floor: float, margin: float) -> str:
    """The threshold's sentence for a calibration's ``how``."""
    imps = np.array([r["best_improvement"] for r in rows])
    gated = max((r["best_gated_improvement"] for r in rows), default=0.0)
    n_gated = sum(r["best_gated_family"] is not None for r in rows)
    return (f"Largest held-out improvement bought without an effect by a family that also passed the BIC and raw "
            f"held-out tests: {100 * gated:.2f} % ({n_gated} of {len(rows)} records had such a family); by any "
            f"family: {100 * imps.max():.2f} % (median {100 * np.median(imps):.2f} %); threshold = "
            f"max({floor:.0%}, {margin:g} x the first) = {100 * gated_threshold(rows, floor, margin):.2f} %.")


def later_thresholds(rows: Sequence[dict], first: tuple[float, float], margin: float) -> tuple[float, float]:
    """The later steps' gated and held-out-alone thresholds (``engine.Engine.thresholds_at``): ``margin`` x the
    largest second-step improvement bought on records with one effect by a family that passed the other tests
    (and, for the alone one, that the raw test let through), never below the first step's (``first``), and the
    alone one never below the gated one."""
    gated = max(first[0], margin * max((r["best_gated_improvement"] for r in rows), default=0.0))
    alone = max(gated, first[1], margin * max((r["best_alone_improvement"] for r in rows), default=0.0))
    return gated, alone


def later_summary(rows: Sequence[dict], first: tuple[float, float], margin: float) -> str:
    """The later thresholds' sentences for a calibration's ``how_later``."""
    gated, alone = later_thresholds(rows, first, margin)
    parts = []
    for tag in ("gated", "alone"):
        top = max(rows, key=lambda r: r[f"best_{tag}_improvement"]) if rows else None
        parts.append(f"{100 * top[f'best_{tag}_improvement']:.2f} % ({top[f'best_{tag}_family']} after "
                     f"{top['effect']}, seed {top['seed']})"
                     if top and top[f"best_{tag}_family"] and top[f"best_{tag}_improvement"] > 0 else "none")
    return (f"On the {len(rows)} records whose first step named their effect, the largest positive second-step "
            f"improvement of a family that passed the other tests was {parts[0]}, and of one the raw test let "
            f"through whatever the BIC {parts[1]}. Later thresholds = max(the first step's, {margin:g} x those) = "
            f"{100 * gated:.2f} % and {100 * alone:.2f} %.")
