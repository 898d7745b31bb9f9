"""Report section: the diagnosis of the real mock-loop recordings (FDA MCL database).

Runs the Windkessel diagnosis on each bundled file (two in quick mode), then on
the committed excerpts of files of the same database that are not bundled (one
in quick mode), and shows what it names, what it improves on the held-out
beats, and what stays unexplained. Never: tune anything per file; every
sentence is built from results.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

ORDER = 60
TITLE = "Diagnosis: real mock-loop recordings (FDA MCL)"
# The committed run of verify.benchmarks.fda_excerpts: whether an excerpt gives its whole file's verdict.
EXCERPT_CHECK = Path(__file__).resolve().parents[2] / "data" / "benchmarks" / "fda_excerpts.json"


def _remains(f: str, d: dict, ch: str) -> str:
    """Where what no family explains sits, in words."""
    loc = d["located"]["after"][ch]
    pv = d["parameters"]["final"]["P_venous_mmHg"]["value"]
    ph = loc["phase"]
    part = "diastole" if ph["peak_interval"][0] >= ph["systole_end_phase"] else "systole"
    return (f"{f}: what remains peaks at {ph['peak_value']:+.2f} mmHg in phase {ph['peak_interval'][0]:.2f}-"
            f"{ph['peak_interval'][1]:.2f} ({part}; systole ends at {ph['systole_end_phase']:.2f}); its "
            f"spectrum peaks at harmonic {loc['frequency']['peak_harmonic']:.1f} of the beat rate."
            + (" A pressure wave in diastole with no inflow to match is what a lumped (delay-free) model "
               "cannot make: consistent with a reflected wave in the loop's tubing." if part == "diastole"
               else " The systolic shape is not reproduced by any lumped family.")
            + (f" The fitted P_venous ({pv:.0f} mmHg) is far above an open reservoir's pressure: the diastolic "
               "decay is not one exponential to the reservoir." if pv > 20 else ""))


def _diagnosed(ctx, folder: Path, files: list[str]) -> str:
    """The summary sentence, the list of what remains, the table and the per-file pages of ``files``."""
    from verify.diagnose.engine import diagnose
    from verify.diagnose.fda import read_fda_csv
    from verify.diagnose.fda_verdict import verdict_row
    from verify.diagnose.nominal.windkessel import Windkessel2
    from verify.diagnose.report_page import evidence_figure, fragment
    from verify.report import table_html

    nominal = Windkessel2()
    ch = nominal.outputs[0]
    rows, details, where = [], [], []
    for f in files:
        diag = diagnose(read_fda_csv(folder / f), nominal)
        d = diag.to_json()
        rows.append({"file": f, **verdict_row(d, ch), "seconds": diag.timing_s})
        if d["unexplained"]:
            where.append(_remains(f, d, ch))
        fig = ctx.figure(evidence_figure(diag), f"diag_fda_{f.split('_COres')[0]}",
                         f"{f}: evidence (per-beat residual, phase-binned held-out residual, PSD, ACF, CCF, beats)")
        details.append(f"<details><summary><b>{html.escape(f)}</b>: {html.escape(d['effect'])}</summary>"
                       f"{fragment(diag, fig)}</details>")
    named = [r for r in rows if r["effect"] not in ("none", "unexplained")]
    unexpl = [r for r in rows if r["remaining chi2/bin"]]
    summary = (f"<p>{len(rows)} recording(s) diagnosed with the two-element Windkessel driven by the measured "
               f"central flow (training: first 60 % of the beats; held out: the rest). A family was named on "
               f"{len(named)} of them"
               + (": " + "; ".join(f"{html.escape(r['file'])} -> {html.escape(r['in order'])} "
                                    f"(held-out rms {r['held-out change']})" for r in named) if named else "")
               + f". Structure that no lumped family explains remains on {len(unexpl)} of {len(rows)}.</p>")
    if where:
        summary += "<ul>" + "".join(f"<li>{html.escape(w)}</li>" for w in where) + "</ul>"
    return summary + table_html(rows) + "".join(details)


def _excerpt_check() -> str:
    """What the committed excerpt check says: the bundled files' verdicts, whole and on their first seconds."""
    if not EXCERPT_CHECK.exists():
        return ("<p class='fail'>No committed run of <code>python -m verify.benchmarks.fda_excerpts</code>: "
                "whether an excerpt gives its whole file's verdict is not shown.</p>")
    res = json.loads(EXCERPT_CHECK.read_text())
    agree = [r for r in res["bundled"] if r["agree"]]
    differ = [r for r in res["bundled"] if not r["agree"]]
    return (f"<p>Is an excerpt a fair stand-in? On the bundled files, the first {res['excerpt_s']:g} s give the "
            f"families of the whole file, in the same order, on {len(agree)} of {len(res['bundled'])} "
            "(committed run of <code>python -m verify.benchmarks.fda_excerpts</code>)"
            + ("; they differ on " + "; ".join(
                f"{html.escape(r['file'])} ({html.escape(', '.join(r['whole']['effects']))} whole, "
                f"{html.escape(', '.join(r['excerpt']['effects']))} on the excerpt)" for r in differ) if differ else "")
            + ".</p>")


def build(ctx) -> str:
    from verify.diagnose.fda import BUNDLED_FILES, EXCERPT_FILES, EXCERPT_S, bundled_fda_dir, excerpt_fda_dir

    folder = bundled_fda_dir()
    if folder is None:
        out = ("<p class='fail'>The FDA MCL files were not found (set COMPLIANCE_FDA_DIR, or put them in "
               "data/fda-mcl/); nothing diagnosed.</p>")
    else:
        files = [f for f in BUNDLED_FILES if (folder / f).exists()]
        if ctx.quick:
            files = files[:1] + [f for f in files if f.startswith("HD")][:1]
        out = "<h3>The bundled files</h3>" + _diagnosed(ctx, folder, files)
    ex_dir = excerpt_fda_dir()
    ex_files = [f for f in EXCERPT_FILES if (ex_dir / f).exists()]
    if ctx.quick:
        ex_files = ex_files[:1]
    out += (f"<h3>Files of the database that are not bundled (their first {EXCERPT_S:g} s)</h3>"
            "<p>Copied as stored from the database (data/fda-mcl-excerpts/README.md: which files, from where, "
            "how checked) and diagnosed as they are; nothing was tuned on them.</p>" + _excerpt_check())
    if len(ex_files) < len(EXCERPT_FILES) and not ctx.quick:
        out += (f"<p class='fail'>Only {len(ex_files)} of the {len(EXCERPT_FILES)} excerpts are in "
                f"{html.escape(str(ex_dir))}.</p>")
    return out + (_diagnosed(ctx, ex_dir, ex_files) if ex_files else "")
