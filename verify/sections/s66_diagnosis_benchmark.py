"""Report section: how well the chamber diagnosis does, from the committed benchmark run.

The benchmark (85 synthetic recordings, about 2 hours on 2 cores) is not run by the
report: this section scores the committed case log ``data/benchmarks/chamber.jsonl``
(with ``verify.benchmarks.diagnose_chamber.score``) and says which commit and setup
it came from (``chamber.json`` beside it). Never: run the benchmark here, or word a
result the rows do not give.
"""

from __future__ import annotations

import functools
import html
import json
from pathlib import Path
from typing import Callable

from verify.benchmarks.chamber_replicate import SAMPLE_LOGS
from verify.benchmarks.diagnose_chamber import in_named_tie

ORDER = 66
TITLE = "Diagnosis: the chamber benchmark (committed run)"
RESULTS = Path(__file__).resolve().parents[2] / "data" / "benchmarks"
# The committed runs kept from before each change of the diagnosis, oldest first, on the same recordings (the
# synth did not change): each is paired with the run after it, the last with the committed one.
HISTORY = (
    {"title": "The beats around a set-point change", "labels": ("left_out", "used"),
     "words": "are replayed and used since session 16; before, they were left out. The same recordings, with "
              "them left out -> used",
     "runs": {"benchmark": "chamber_skip_setpoint.jsonl", "replicate": "chamber_replicate_skip_setpoint.jsonl"}},
    {"title": "The held-out test alone", "labels": ("bic_required", "alone"),
     "words": "names a family since session 17 when its held-out improvement clears a second threshold calibrated "
              "on the no-effect records, whatever the training's BIC; before, a lower BIC was always asked. The same "
              "recordings, the BIC always asked -> the held-out test alone allowed",
     "runs": {"benchmark": "chamber_bic_required.jsonl", "replicate": "chamber_replicate_bic_required.jsonl"}},
)
# the pump experiment (session 15) was run against the oldest kept runs
EARLIER = HISTORY[0]["runs"]
GOALS = {"chamber_family_accuracy": 0.90, "chamber_none_accuracy": 0.90, "chamber_param_within_20pct": 0.80}


def _curve_figure(curves: dict):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(curves), figsize=(4.2 * len(curves), 3.0), squeeze=False)
    for ax, (label, curve) in zip(axes[0], curves.items()):
        key = next(k for k in curve[0] if k not in ("n", "accuracy"))
        xs = [_bin(c[key]) for c in curve]
        acc = [c["accuracy"] if c["accuracy"] is not None else 0.0 for c in curve]
        ax.bar(xs, acc, color="#4a7bb7")
        for i, c in enumerate(curve):
            ax.text(i, acc[i] + 0.02, f"n={c['n']}", ha="center", fontsize=8)
        ax.axhline(GOALS["chamber_family_accuracy"], color="k", lw=0.8, ls="--")
        ax.set_ylim(0, 1.1)
        ax.set_xlabel(label)
        ax.set_ylabel("right family named first")
    fig.tight_layout()
    return fig


def build(ctx) -> str:
    from verify.benchmarks.diagnose_chamber import score
    from verify.report import table_html

    log, meta_path = RESULTS / "chamber.jsonl", RESULTS / "chamber.json"
    if not log.exists() or not meta_path.exists():
        return f"<p class='fail'>No committed benchmark run in {html.escape(str(RESULTS))}; nothing to show.</p>"
    logs = _committed_logs()
    rows = logs("chamber.jsonl")
    meta = json.loads(meta_path.read_text(encoding="utf-8"))
    s = score(rows)
    fam_rows = {}
    for r in rows:
        if r["effect"] == "none":
            continue
        f = fam_rows.setdefault(r["effect"], {"family": r["effect"], "right": 0, "cases": 0, "missed as": [],
                                              "enlarged": 0})
        f["cases"] += 1
        f["right"] += bool(r["correct"])
        f["enlarged"] += bool(r.get("footprint_enlarged"))  # no key: a row from before the floor, not enlarged
        if not r["correct"]:
            figs = [f"{r[k]:.2g}" for k in ("footprint_visible_rel_noise", "footprint_visible_locked_rel_noise")
                    if r.get(k) is not None]  # a row from before session 13 has neither
            f["missed as"].append(r["named"] + (f" ({'/'.join(figs)})" if figs else ""))
    table = [{"family": f["family"], "named first": f"{f['right']}/{f['cases']}",
              "enlarged by the footprint floor": f"{f['enlarged']}/{f['cases']}",
              "the misses were answered": ", ".join(f["missed as"]) or "-"} for f in fam_rows.values()]
    none = [r for r in rows if r["effect"] == "none"]
    curves = {"imprint / noise (the synth's size)": s["chamber_detection_curve"]}
    if "chamber_detection_curve_footprint" in s:
        curves["footprint / noise (left after recalibration)"] = s["chamber_detection_curve_footprint"]
    elif "chamber_detection_curve_footprint_refit" in s:  # the synth's chord refit where no full one was run
        curves["footprint / noise (the synth's refit)"] = s["chamber_detection_curve_footprint_refit"]
    if "chamber_detection_curve_footprint_beat" in s and "chamber_detection_curve_visible" not in s:
        curves["per-beat footprint / noise (the synth's refit)"] = s["chamber_detection_curve_footprint_beat"]
    if "chamber_detection_curve_footprint_beat_replay" in s:
        curves["per-beat replay footprint / noise (the synth's replay)"] = s[
            "chamber_detection_curve_footprint_beat_replay"]
    visible = ""
    if "chamber_detection_curve_visible" in s:
        curves["visible footprint / noise (the diagnosis's calibration)"] = s["chamber_detection_curve_visible"]
        if "chamber_detection_curve_visible_locked" in s:
            curves["its phase-locked part / noise"] = s["chamber_detection_curve_visible_locked"]
        visible = ("<p>In brackets after a miss: its <em>visible footprint</em>, what the diagnosis's own "
                   "calibration leaves of the planted effect on the same recording without noise (rms over the "
                   "held-out beats, largest channel, over that channel's noise; "
                   "<code>verify.benchmarks.chamber_visible</code>), and after the slash its phase-locked part "
                   "(the same averaged over the held-out beats per phase bin, what the beat-averaged test sees). "
                   "Per bin of the first (named first / cases): "
                   + "; ".join(f"{html.escape(_bin(c['footprint_visible_rel_noise']))}: "
                               f"{round((c['accuracy'] or 0.0) * c['n'])}/{c['n']}"
                               for c in s["chamber_detection_curve_visible"]) + ".</p>")
    fig = ctx.figure(_curve_figure(curves), "diag_chamber_benchmark", "Chamber benchmark: detection curves")
    intro = (f"<p>{html.escape(meta['setup'])}: {len(rows)} cases, run on commit "
             f"{html.escape(meta['commit'])} ({html.escape(meta['date'])}, {html.escape(meta['machine'])}). "
             f"{html.escape(meta.get('note', ''))}</p>")
    nones = (f"<p>Recordings without an effect answered <code>none</code>: "
             f"{sum(r['correct'] for r in none)}/{len(none)}"
             + (f"; the others were answered {html.escape(', '.join(r['named'] for r in none if not r['correct']))}"
                if any(not r["correct"] for r in none) else "") + ".</p>")
    samples = _samples(logs)
    # CHOICE (session 25): the figures first, the run history folded away. A bench engineer reads what the
    # diagnosis gets right and where it misses; how each sample was run and what earlier engines did is
    # provenance, kept whole but behind a summary line.
    return (_lead(samples) + table_html(_goals(s, samples)) + table_html(_sample_table(samples))
            + "<p>Per family, on the committed benchmark (the misses with their visible footprint, below) and "
              "over every committed sample:</p>" + table_html(_family_table(table, samples)) + visible + nones
            + fig + _later_steps(logs) + _limits(logs)
            + _fold("How each sample was run, and what was re-run since", intro + _replicate(logs))
            + _fold("Experiments and earlier engines (not what the committed engine names)",
                    _history(logs) + _pump_experiment(logs) + _beat_floor_experiment(logs)))


def _fold(summary: str, body: str) -> str:
    """``body`` behind a one-line ``<details>`` summary (nothing where the body is empty)."""
    return f"<details><summary>{html.escape(summary)}</summary>{body}</details>" if body else ""


def _samples(logs: Callable[[str], list[dict]]) -> list[tuple[str, dict, list[dict]]]:
    """(label, meta, rows) of every committed one-effect sample in SAMPLE_LOGS' order, the benchmark first; a
    sample whose log or meta file is missing is left out."""
    out = []
    for n, stem in enumerate(SAMPLE_LOGS):
        meta_path, rs = RESULTS / f"{stem}.json", logs(f"{stem}.jsonl")
        if rs and meta_path.exists():
            label = "benchmark" if stem == "chamber" else f"replicate {n}"
            out.append((label, json.loads(meta_path.read_text(encoding="utf-8")), rs))
    return out


def _pooled(samples: list[tuple[str, dict, list[dict]]]) -> list[dict]:
    return [r for _label, _meta, rs in samples for r in rs]


def _lead(samples: list[tuple[str, dict, list[dict]]]) -> str:
    """The section in two sentences: the family figure on the benchmark and pooled, against the goal, and what
    the pooled misses were answered (``none``, another family, ``unexplained``)."""
    bench, every = samples[0][2], _pooled(samples)
    k, n = _right(every)
    goal = GOALS["chamber_family_accuracy"]
    misses = [r for r in every if r["effect"] != "none" and not r["correct"]]
    absorbed = [r for r in misses if r["named"] == "none"]
    lost = [r for r in misses if r["named"] == "unexplained"]
    other = len(misses) - len(absorbed) - len(lost)
    by_family: dict[str, int] = {}
    for r in absorbed:
        by_family[r["effect"]] = by_family.get(r["effect"], 0) + 1
    worst = ", ".join(f"{k} {v}" for k, v in sorted(by_family.items(), key=lambda kv: (-kv[1], kv[0])))
    pooled = ("" if len(samples) == 1 else
              f" and {_k_of_n(k, n)} over all {len(samples)} committed samples pooled")
    met = "met" if n and k / n >= goal else "not met"
    tied = sum(in_named_tie(r) for r in misses)
    return (f"<p><strong>In short.</strong> The right family is named first in {_k_of_n(*_right(bench))} of the "
            f"benchmark's effect recordings{pooled}: the goal of {goal:.2f} is {met}. Of the {len(misses)} "
            f"misses{' pooled' if len(samples) > 1 else ''}, {len(absorbed)} were answered <code>none</code>"
            + (f" ({html.escape(worst)})" if worst else "")
            + f", {other} another family and {len(lost)} <code>unexplained</code>."
            + (f" In {tied} of the {other}, the planted family is reported tied with the one named (an alias the "
               f"recording cannot tell apart, with a bench check for each): counted so, the planted family is in "
               f"the answer in {_k_of_n(k + tied, n)}. The goal counts the first name only."
               if tied else "") + "</p>")


def _right(rows: list[dict], none: bool = False) -> tuple[int, int]:
    sel = [r for r in rows if (r["effect"] == "none") == none]
    return sum(bool(r["correct"]) for r in sel), len(sel)


def _goals(bench_score: dict, samples: list[tuple[str, dict, list[dict]]]) -> list[dict]:
    """Each goal of the issue on the benchmark (``bench_score``, its rows' ``score``), and (with more than one
    sample) on all samples pooled."""
    from verify.benchmarks.diagnose_chamber import score

    scored = {"benchmark": bench_score}
    if len(samples) > 1:
        scored["pooled"] = score(_pooled(samples))
    out = []
    for key, goal in GOALS.items():
        row = {"key": key, "goal": f">= {goal:.2f}"}
        for name, s in scored.items():
            v, ci = s[key], s[key + "_ci95"]
            suffix = "" if name == "benchmark" else f" ({name})"
            row.update({f"measured{suffix}": "-" if v is None else f"{v:.3f}",
                        f"95 % interval (Wilson){suffix}": "-" if ci is None else f"{ci[0]:.3f}-{ci[1]:.3f}",
                        f"met{suffix}": "-" if v is None else ("yes" if v >= goal else "no")})
        out.append(row)
    return out


def _sample_table(samples: list[tuple[str, dict, list[dict]]]) -> list[dict]:
    """One row per committed sample: its seeds, the commit it ran on, its three figures and its misses."""
    rows = []
    for label, meta, rs in samples:
        named_ok = [r for r in rs if r["effect"] != "none" and r["correct"]]
        rows.append({"sample": label, "seeds from": str(min(r["seed"] for r in rs)),
                     "run on": f"{meta['commit']}, {meta['date']}",
                     "right family first": _cell(*_right(rs)), "no effect: none": _cell(*_right(rs, True)),
                     "parameter within 20 %": f"{sum(bool(r['param_ok']) for r in named_ok)}/{len(named_ok)}",
                     "missed (planted seed: answered)": ", ".join(
                         f"{r['effect']} {r['seed']}: {r['named']}" for r in rs
                         if r["effect"] != "none" and not r["correct"]) or "-"})
    return rows


def _family_table(bench_table: list[dict], samples: list[tuple[str, dict, list[dict]]]) -> list[dict]:
    """The benchmark's per-family table with each family's pooled count beside it."""
    every = _pooled(samples)
    out = []
    for row in bench_table:
        k, n = _right([r for r in every if r["effect"] == row["family"]])
        out.append({"family": row["family"], "named first": row["named first"], "pooled": f"{k}/{n}",
                    **{c: v for c, v in row.items() if c not in ("family", "named first")}})
    return out


def _cell(k: int, n: int) -> str:
    """``k/n (lo-hi)``, the 95 % Wilson interval, for a table cell (``_k_of_n`` without its words)."""
    return _k_of_n(k, n, "")


def _committed_logs() -> Callable[[str], list[dict]]:
    """A reader of the committed case logs in RESULTS by file name, each read once however many paragraphs pair
    it ([] for one not committed)."""
    from verify.benchmarks.diagnose_chamber import read_log

    @functools.lru_cache(maxsize=None)
    def logs(name: str) -> list[dict]:
        return read_log(RESULTS / name) if (RESULTS / name).exists() else []

    return logs


# each committed replicate's heading; the samples themselves are chamber_replicate.SAMPLE_LOGS (a replicate
# without a heading here stops the import rather than drop out of the report)
_HEADINGS = {"chamber_replicate": "Replicate on fresh seeds",
             "chamber_replicate2": "Second replicate on fresh seeds (seeds 40000+, drawn in session 17)",
             "chamber_replicate3": "Third replicate on fresh seeds (seeds 50000+, drawn in session 20 on the "
                                   "thresholds of 46 no-effect records)",
             "chamber_replicate4": "Fourth replicate on fresh seeds (seeds 80000+, drawn in session 22 to judge "
                                   "the raw-evidence route)",
             "chamber_replicate5": "Fifth replicate on fresh seeds (seeds 90000+, drawn in session 23 on the "
                                   "raw-evidence route without its BIC condition)",
             "chamber_replicate6": "Sixth replicate on fresh seeds (seeds 100000+, drawn in session 24 on the "
                                   "same engine as the fifth)",
             "chamber_replicate7": "Seventh replicate on fresh seeds (seeds 110000+, drawn in session 24, the first "
                                   "sample on which dropping the raw condition is asked of unread rows)",
             "chamber_replicate8": "Eighth replicate on fresh seeds (seeds 120000+, drawn in session 24, the first "
                                   "whose rows log vetoed_by_raw_test and nominal_shift)",
             "chamber_replicate9": "Ninth replicate on fresh seeds (seeds 130000+, drawn in session 25 with nothing "
                                   "changed in what the engine names)",
             "chamber_replicate10": "Tenth replicate on fresh seeds (seeds 150000+, drawn in session 26 on the same "
                                    "engine)"}
REPLICATES = tuple((stem, _HEADINGS[stem]) for stem in SAMPLE_LOGS if stem != "chamber")


def _replicate(logs: Callable[[str], list[dict]]) -> str:
    """The independent replicates on fresh seeds (``verify.benchmarks.chamber_replicate``, REPLICATES), where
    committed, and all pooled with the benchmark (``logs``: ``_committed_logs``)."""
    shown = []
    for stem, heading in REPLICATES:
        meta_path = RESULTS / f"{stem}.json"
        rs = logs(f"{stem}.jsonl")
        if rs and meta_path.exists():
            shown.append((heading, json.loads(meta_path.read_text(encoding="utf-8")), rs))
    if not shown:
        return ""
    out = []
    for n, (heading, meta, rs) in enumerate(shown):
        missed = ", ".join(f"{r['effect']} {r['seed']} as {r['named']}" for r in rs
                           if r["effect"] != "none" and not r["correct"]) or "none"
        pooled = ""
        if n == len(shown) - 1:
            every = logs("chamber.jsonl") + [r for _h, _m, x in shown for r in x]
            others = {1: "", 2: " and the other replicate"}.get(len(shown), " and the other replicates")
            pooled = (f" Pooled with the benchmark{others}: "
                      f"{_frac(every, False)} and {_frac(every, True)}.")
        out.append(f"<p><strong>{html.escape(heading)}</strong> ({html.escape(meta['setup'])}; run on commit "
                   f"{html.escape(meta['commit'])}, {html.escape(meta['date'])}): the right family named first in "
                   f"{_frac(rs, False)}, recordings without an effect answered <code>none</code> in "
                   f"{_frac(rs, True)}. Missed: {html.escape(missed)}.{pooled} "
                   f"{html.escape(meta.get('note', ''))}</p>")
    return "".join(out)


SAMPLES = tuple(p.name for p in SAMPLE_LOGS.values())


def _later_steps(logs: Callable[[str], list[dict]]) -> str:
    """The forward search past its first step: the later steps' own thresholds (``Engine.thresholds_at``), the
    committed one-effect records that still carry more than one name, and the two-effect cases
    (``verify.benchmarks.chamber_pairs``) where committed."""
    from verify.benchmarks.chamber_pairs import COMMITTED, read_log, score
    from verify.diagnose.engine import load_threshold
    from verify.diagnose.nominal.chamber import Chamber

    thr = load_threshold(Chamber())
    out = []
    if "heldout_improvement_later" in thr:
        every = [r for f in SAMPLES for r in logs(f) if r["effect"] != "none"]
        extra = [r for r in every if len([e for e in r["effects"] if e != "unexplained"]) > 1]
        listed = ", ".join(f"{r['effect']} {r['seed']} as {' + '.join(r['effects'])}" for r in extra) or "none"
        out.append(f"<p><strong>The forward search's later steps</strong> are judged on their own thresholds, "
                   f"{100 * thr['heldout_improvement_later']:.1f} % (and "
                   f"{100 * thr['heldout_improvement_alone_later']:.1f} % for the held-out test alone), where the "
                   f"first name needs {100 * thr['heldout_improvement']:.1f} % (and "
                   f"{100 * thr.get('heldout_improvement_alone', float('inf')):.1f} %). One-effect records of the "
                   f"committed samples named with more than one family: {len(extra)} of {len(every)} "
                   f"({html.escape(listed)}).</p>"
                   + _fold("How the later steps' thresholds were calibrated",
                           f"<p>{html.escape(thr.get('how_later', ''))}</p>" if thr.get("how_later") else ""))
    log = RESULTS / COMMITTED.name
    meta_path = log.with_suffix(".json")
    if log.exists() and meta_path.exists():
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        rows = read_log(log)
        sc = score(rows)

        def fr(key: str) -> str:
            return _k_of_n(sc[key]["k"], sc[key]["n"])

        cases = "; ".join(f"{' + '.join(r['planted'])} (seed {r['seed']}): {' + '.join(r['effects']) or 'none'}"
                          for r in rows)
        out.append(f"<p><strong>Two concealed effects in one recording</strong> ({html.escape(meta['setup'])}; run "
                   f"on commit {html.escape(meta['commit'])}, {html.escape(meta['date'])}): both planted families "
                   f"named in {fr('chamber_pairs_both_named')} cases, the first name a planted one in "
                   f"{fr('chamber_pairs_first_planted')}, planted effects named {fr('chamber_pairs_effects_named')}, "
                   f"cases with a name that was not planted {fr('chamber_pairs_with_false_name')}, and of the named "
                   f"effects {fr('chamber_pairs_param_within_20pct')} with the parameter within 20 %.</p>"
                   + _fold("Each pair, planted -> named, and the run notes",
                           f"<p>Planted -&gt; named: {html.escape(cases)}.</p><p>{html.escape(meta.get('note', ''))}</p>"))
    return "".join(out)


def _limits(logs: Callable[[str], list[dict]]) -> str:
    """How often the diagnosis's 95 % intervals and bounds held the truth (``verify.benchmarks.chamber_limits``),
    where committed."""
    from verify.benchmarks.chamber_limits import score

    rows, meta_path = logs("chamber_limits.jsonl"), RESULTS / "chamber_limits.json"
    if not rows or not meta_path.exists():
        return ""
    meta = json.loads(meta_path.read_text(encoding="utf-8"))
    s = score(rows)

    def held(k: str) -> str:
        f = s[k]
        failed = f"; not: {', '.join(f['failed'])}" if f["failed"] else ""
        return f"{f['held']}/{f['of']}{failed}"

    return (f"<p><strong>The 95 % bounds against the truth</strong> ({html.escape(meta['setup'])}; run on commit "
            f"{html.escape(meta['commit'])}, {html.escape(meta['date'])}; {s['reproduced']}/{s['cases']} cases gave "
            "their committed first name again). A diagnosis states a 95 % interval for the parameter it names and a "
            "95 % bound for every family it does not (<code>limits</code> in <code>diagnosis.json</code>). The "
            f"named parameter's interval held the truth in {html.escape(held('named_interval'))}. A planted family "
            f"that was not named had its truth inside the stated bound in {html.escape(held('bound_not_named'))}. "
            "On the records without an effect, the two-sided bounds held 0 in "
            f"{html.escape(held('none_two_sided_hold_zero'))}.</p>"
            + _fold("Run notes", f"<p>{html.escape(meta['note'])}</p>" if meta.get("note") else ""))


def _frac(rs: list[dict], none: bool) -> str:
    """Right / cases of the effect (``none`` False) or no-effect cases of ``rs``, with its interval."""
    return _k_of_n(*_right(rs, none))


def _k_of_n(k: int, n: int, words: str = "95 % interval ") -> str:
    """``k/n`` with its 95 % Wilson interval (none for n = 0), after ``words``."""
    from verify.benchmarks.diagnose_chamber import wilson_ci95

    ci = wilson_ci95(k, n)
    return f"{k}/{n}" + ("" if ci is None else f" ({words}{ci[0]:.2f}-{ci[1]:.2f})")


def _pump_experiment(logs: Callable[[str], list[dict]]) -> str:
    """The fitted-pump-flow experiment (``verify.benchmarks.chamber_pump_input``), where its rows are committed:
    per sample, the rows it was run against (EARLIER where kept, else the committed ones) against the experiment's
    on the same cases, and the first names it changed."""
    from verify.benchmarks.chamber_pump_input import paired

    log, meta_path = RESULTS / "chamber_pump_input.jsonl", RESULTS / "chamber_pump_input.json"
    if not log.exists() or not meta_path.exists():
        return ""
    meta = json.loads(meta_path.read_text(encoding="utf-8"))
    rows = logs(log.name)
    # the experiment was paired with the rows of its day: the earlier runs where they are kept (EARLIER)
    earlier = {k: RESULTS / f for k, f in EARLIER.items()}
    current = {"benchmark": "chamber.jsonl", "replicate": "chamber_replicate.jsonl"}
    samples = {k: logs(earlier[k].name if earlier[k].exists() else current[k]) for k in ("replicate", "benchmark")}
    parts = []
    for name, committed in samples.items():
        p = paired(committed, rows)
        if not p["cases"]:
            continue
        acc = {k: p[k]["chamber_family_accuracy"] for k in ("logged_flow", "fitted_pump")}
        nones = {k: p[k]["chamber_none_accuracy"] for k in ("logged_flow", "fitted_pump")}
        changed = ", ".join(f"{c['effect']} {c['seed']} {c['logged_flow']} -> {c['fitted_pump']}"
                            for c in p["changed"]) or "none"
        parts.append(f"{name} ({p['cases']} cases, the fit used on {p['pump_fit_used']}): right family named "
                     f"first {_fmt(acc['logged_flow'])} -> {_fmt(acc['fitted_pump'])}, no effect answered none "
                     f"{_fmt(nones['logged_flow'])} -> {_fmt(nones['fitted_pump'])}; first names changed: {changed}")
    if not parts:
        return ""
    against = ("The rows it was run against (those of its day, before the set-point beats were used)"
               if any(f.exists() for f in earlier.values()) else "Committed rows")
    return (f"<p><strong>Experiment, not the engine: the pump flow replayed from its fitted half-sine</strong> "
            f"({html.escape(meta['setup'])}; run on commit {html.escape(meta['commit'])}, "
            f"{html.escape(meta['date'])}). {against} -> the experiment's, on the same recordings: "
            f"{html.escape('; '.join(parts))}. {html.escape(meta.get('note', ''))}</p>")


# the per-beat replay floor experiment (session 18): each committed sample and its rows under the experiment
BEAT_FLOOR = (("benchmark", "chamber.jsonl", "chamber_beat_floor.jsonl"),
              ("replicate", "chamber_replicate.jsonl", "chamber_replicate_beat_floor.jsonl"),
              ("second replicate", "chamber_replicate2.jsonl", "chamber_replicate2_beat_floor.jsonl"))


def _beat_floor_experiment(logs: Callable[[str], list[dict]]) -> str:
    """The floor held for the per-beat replay footprint (``synthesize(beat_floor=True)``,
    ``verify.benchmarks.chamber_synth_experiment``), where its rows are committed: per sample the committed rows
    against the experiment's on the same cases, all samples pooled, and what a closed-loop recalibration leaves
    of the records it re-sized."""
    from verify.benchmarks.chamber_pump_input import paired

    meta_path = RESULTS / "chamber_beat_floor.json"
    if not meta_path.exists():
        return ""
    meta = json.loads(meta_path.read_text(encoding="utf-8"))
    parts, pooled, resized = [], {"committed": [], "beat_floor": []}, []
    for name, committed_log, exp_log in BEAT_FLOOR:
        exp, committed = logs(exp_log), logs(committed_log)
        p = paired(committed, exp, ("committed", "beat_floor"))
        if not p["cases"]:
            continue
        keys = {(r["effect"], r["seed"]) for r in exp}
        pooled["committed"] += [r for r in committed if (r["effect"], r["seed"]) in keys]
        pooled["beat_floor"] += exp
        resized += [r for r in exp if not r.get("reused", True)]
        fig = {k: f"{_fmt(p['committed'][k])} -> {_fmt(p['beat_floor'][k])}"
               for k in ("chamber_family_accuracy", "chamber_none_accuracy", "chamber_param_within_20pct")}
        changed = ", ".join(f"{c['effect']} {c['seed']} {c['committed']} -> {c['beat_floor']}"
                            for c in p["changed"]) or "none"
        parts.append(f"{name} ({p['cases']} cases, {sum(not r.get('reused', True) for r in exp)} re-sized): right "
                     f"family named first {fig['chamber_family_accuracy']}, no effect answered none "
                     f"{fig['chamber_none_accuracy']}, parameters within 20 % {fig['chamber_param_within_20pct']}; "
                     f"first names changed: {changed}")
    if not parts:
        return ""
    loud = sorted((r for r in resized if (r.get("footprint_rel_noise_refit") or 0.0) > 1.0),
                  key=lambda r: r["footprint_rel_noise_refit"])
    left = ("" if not loud else
            f" Of the {len(resized)} re-sized records, {len(loud)} leave more than the noise after a closed-loop "
            f"recalibration (the synth's refit, {loud[0]['footprint_rel_noise_refit']:.2f}-"
            f"{loud[-1]['footprint_rel_noise_refit']:.2f} x noise: "
            + ", ".join(f"{r['effect']} {r['seed']}" for r in loud) + ").")
    return (f"<p><strong>Experiment, not the benchmark's sizing: each effect sized so that a replay of each beat "
            f"from its start still sees half its drawn size</strong> ({html.escape(meta['setup'])}; run on commit "
            f"{html.escape(meta['commit'])}, {html.escape(meta['date'])}). The committed rows -&gt; the "
            f"experiment's, on the same cases: {html.escape('; '.join(parts))}. All samples pooled, the right "
            f"family named first: {_frac(pooled['committed'], False)} -&gt; {_frac(pooled['beat_floor'], False)}."
            f"{html.escape(left)} {html.escape(meta.get('note', ''))}</p>")


def _history(logs: Callable[[str], list[dict]]) -> str:
    """What each change of the diagnosis in HISTORY changed: its kept earlier runs (benchmark and replicate)
    against the run after it on the same cases (the next kept one, or the committed one); a paragraph per change
    whose earlier runs are kept (``logs``: ``_committed_logs``)."""
    from verify.benchmarks.chamber_pump_input import paired

    committed = {"benchmark": "chamber.jsonl", "replicate": "chamber_replicate.jsonl"}
    out = []
    for i, change in enumerate(HISTORY):
        later = HISTORY[i + 1]["runs"] if i + 1 < len(HISTORY) else committed
        parts = []
        for name, f in change["runs"].items():
            before, after = logs(f), logs(later[name])
            if not before or not after:
                continue
            a, b = change["labels"]
            p = paired(before, after, (a, b))
            if not p["cases"]:
                continue
            fig = {k: f"{_fmt(p[a][k])} -> {_fmt(p[b][k])}"
                   for k in ("chamber_family_accuracy", "chamber_none_accuracy", "chamber_param_within_20pct")}
            changed = ", ".join(f"{c['effect']} {c['seed']} {c[a]} -> {c[b]}" for c in p["changed"]) or "none"
            parts.append(f"{name} ({p['cases']} cases): right family named first {fig['chamber_family_accuracy']}, "
                         f"no effect answered none {fig['chamber_none_accuracy']}, parameters within 20 % "
                         f"{fig['chamber_param_within_20pct']}; first names changed: {changed}")
        if parts:
            out.append(f"<p><strong>{html.escape(change['title'])}</strong> {html.escape(change['words'])}: "
                       f"{html.escape('; '.join(parts))}.</p>")
    return "".join(out)


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def _bin(edges: list[float]) -> str:
    lo, hi = edges
    return f"{lo:g}-{hi:g}" if hi < 10 else f">= {lo:g}"
