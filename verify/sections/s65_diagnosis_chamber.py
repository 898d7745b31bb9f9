"""Report section: the chamber diagnosis of the bundled example bench recording.

The recording (data/chamber-example/) was made by ``compliance synth`` with one left-out
effect planted at 1.5 x the sensor noise (a visible-in-the-residual size; the benchmark's
concealed cases are 0.3-0.7 x). The diagnosis reads only the recording; the planted truth
(truth.json beside it) is read here afterwards, to show whether the diagnosis got it right.
Never: pass the truth to the diagnosis, or word a result the numbers do not give.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

ORDER = 65
TITLE = "Diagnosis: a chamber bench recording (bundled example)"
EXAMPLE = Path(__file__).resolve().parents[2] / "data" / "chamber-example"


def build(ctx) -> str:
    from ref.recording import read_recording
    from verify.diagnose.engine import diagnose
    from verify.diagnose.nominal.chamber import Chamber
    from verify.diagnose.report_page import evidence_figure, fragment
    from verify.report import table_html

    rec_path = EXAMPLE / "recording.parquet"
    if not rec_path.exists():
        return f"<p class='fail'>The bundled example {html.escape(str(rec_path))} is missing; nothing diagnosed.</p>"
    diag = diagnose(read_recording(rec_path), Chamber())
    d = diag.to_json()
    truth = json.loads((EXAMPLE / "truth.json").read_text(encoding="utf-8"))
    planted = truth["effect"]
    (pname, pval), = [(k, v) for k, v in truth["parameters"].items() if isinstance(v, (int, float))][:1]
    fitted = d["parameters"]["final"].get(f"{planted}.{pname}")
    right = d["effect"] == planted
    rows = [{"": "planted (truth.json, not read by the diagnosis)", "effect": planted, "parameter": pname,
             "value": f"{pval:.4g}", "uncertainty (1 sigma)": "", "relative error": ""},
            {"": "diagnosis", "effect": d["effect"], "parameter": pname if fitted else "-",
             "value": f"{fitted['value']:.4g}" if fitted else "-",
             "uncertainty (1 sigma)": f"{fitted['sigma']:.2g}" if fitted and fitted.get("sigma") else "-",
             "relative error": f"{100 * (fitted['value'] - pval) / pval:+.1f} %" if fitted else "-"}]
    fit = d["fit"]
    fit_rows = [{"channel": ch, "held-out rms before": fit["heldout_before"][ch],
                 "held-out rms after": fit["heldout_after"][ch],
                 "change": f"{fit['heldout_rms_change_pct'][ch]:+.1f} %"} for ch in fit["heldout_before"]]
    verdict = (f"<p class='pass'>Named the planted effect first: <b>{html.escape(planted)}</b>.</p>" if right else
               f"<p class='fail'>Did not name the planted effect: it said <b>{html.escape(d['effect'])}</b>, "
               f"the truth is <b>{html.escape(planted)}</b>.</p>")
    intro = (f"<p>A {truth['duration_s']:.0f} s synthetic bench recording ({html.escape(rec_path.name)}, "
             f"{truth['operating']['pump_rate_bpm']:.0f} bpm, slope {truth['operating']['slope_mL_per_mmHg']:.2f} "
             f"mL/mmHg, one set-point change) with one effect left out of the nominal model, planted at "
             f"{truth['size_rel_noise']:.2f} x the sensor noise. How it hides: "
             f"{html.escape(truth.get('concealment', ''))}. Diagnosed in {diag.timing_s:.0f} s "
             f"(all families fitted and ranked; training on the first 60 % of the beats, held out the rest).</p>")
    fig = ctx.figure(evidence_figure(diag), "diag_chamber_example", "Chamber example: evidence")
    return (intro + verdict + table_html(rows) + table_html(fit_rows)
            + f"<details><summary>Full diagnosis page</summary>{fragment(diag, fig)}</details>")
