"""The HTML page of one diagnosis: verdict, where, the evidence figure, ranking, parameters, fit.

Turns a `Diagnosis` into a fragment (for `compliance report`) or a standalone
page with the figure embedded (for `compliance diagnose`). Never: fit or
decide anything; every number shown comes from the Diagnosis.
"""

from __future__ import annotations

import base64
import html
import io

import numpy as np

from verify.diagnose.base import Diagnosis, augmentation_classes


def evidence_figure(diag: Diagnosis, channel: str | None = None):
    """Residual per beat, phase-binned residual before/after, PSD, ACF and CCF with bands, beats (one channel)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = diag.arrays[channel or diag.arrays["channels"][0]]
    ch = a["channel"]
    t = a["t_s"]
    fig, ax = plt.subplots(3, 2, figsize=(12, 10.5))
    ax = ax.ravel()
    held = a["held_mask"]
    b = a["beat_starts"]
    tb = t[b[:-1]]
    for key, col, lab in (("r_before", "tab:red", "nominal"),
                          ("r_after", "tab:blue", "with " + (" + ".join(e for e in diag.effects if e != "unexplained")
                                                             or "nothing"))):
        r = a[key]
        # a beat the nominal does not replay (around a set-point change) is all NaN: a gap in the line
        rms = [_rms_finite(r[b[k]:b[k + 1]]) for k in range(len(b) - 1)]
        ax[0].plot(tb, rms, "o-", ms=2.5, lw=0.8, color=col, label=lab)
    if held.any():
        ax[0].axvspan(t[held][0], t[held][-1], color="0.9", zorder=0, label="held out")
    ax[0].set(xlabel="beat start (s)", ylabel=f"per-beat rms residual {ch}", ylim=(0, None),
              title="residual (prediction - measurement) beat by beat")
    ax[0].legend(fontsize=7, loc="lower right")

    nb = a["phase_mean_before"].size
    ph = (np.arange(nb) + 0.5) / nb
    for tag, col in (("before", "tab:red"), ("after", "tab:blue")):
        m, se = a[f"phase_mean_{tag}"], a[f"phase_se_{tag}"]
        ax[1].plot(ph, m, color=col, label="nominal" if tag == "before" else "final model")
        ax[1].fill_between(ph, m - 2 * se, m + 2 * se, color=col, alpha=0.2)
    ax[1].axhline(0, color="k", lw=0.5)
    tw = ax[1].twinx()
    tw.plot(ph, a["phase_input_mean"], color="0.6", lw=0.8, ls="--")
    tw.set_ylabel(f"beat-averaged {a['input_name']}", color="0.5")
    ax[1].set(xlabel="phase within the beat", ylabel=f"beat-averaged residual {ch}",
              title="held-out beats, phase-binned (band: +-2 standard errors)")
    ax[1].legend(fontsize=7)

    f = a["psd_f"]
    ax[2].semilogy(f[1:], a["psd_signal"][1:], color="0.5", lw=0.8, label="measured signal")
    ax[2].semilogy(f[1:], a["psd_before"][1:], color="tab:red", lw=0.8, label="residual, nominal")
    ax[2].semilogy(f[1:], a["psd_after"][1:], color="tab:blue", lw=0.8, label="residual, final")
    ax[2].set(xlabel="frequency (Hz)", ylabel="PSD", xlim=(0, min(60, f[-1])), title="Welch PSD, held-out part")
    ax[2].legend(fontsize=7)

    lag = np.arange(a["acf_before"].size) / a["fs_hz"]
    ax[3].plot(lag, a["acf_before"], color="tab:red", label="nominal")
    ax[3].plot(lag, a["acf_after"], color="tab:blue", label="final")
    ax[3].axhspan(-a["acf_band"], a["acf_band"], color="0.85", label="95 % band (white)")
    ax[3].set(xlabel="lag (s)", ylabel="autocorrelation", title="residual whiteness (held out)")
    ax[3].legend(fontsize=7)

    ax[4].plot(a["ccf_lags_s"], a["ccf_before"], color="tab:red", label="nominal")
    ax[4].plot(a["ccf_lags_s"], a["ccf_after"], color="tab:blue", label="final")
    ax[4].axhspan(-a["acf_band"], a["acf_band"], color="0.85", label="95 % band")
    ax[4].set(xlabel=f"lag of {a['input_name']} (s)", ylabel="cross-correlation",
              title=f"independence of the residual from {a['input_name']}")
    ax[4].legend(fontsize=7)

    idx = np.flatnonzero(held)
    if idx.size:
        i0 = idx[0]
        i1 = min(idx[-1], i0 + int(2.2 * a["fs_hz"]))
        sl = slice(i0, i1)
        ax[5].plot(t[sl], a["measured"][sl], color="k", lw=1, label="measured")
        ax[5].plot(t[sl], a["pred_before"][sl], color="tab:red", lw=0.9, label="nominal")
        ax[5].plot(t[sl], a["pred_after"][sl], color="tab:blue", lw=0.9, ls="--", label="final")
        ax[5].set(xlabel="time (s)", ylabel=ch, title="first held-out beats")
        ax[5].legend(fontsize=7)
    fig.tight_layout()
    return fig


def _fmt(v, nd=4) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}g}"
    return str(v)


def _table(rows: list[list], head: list[str]) -> str:
    h = "".join(f"<th>{html.escape(c)}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>"


def _evidence(r: dict) -> str:
    """The nominal's independent evidence on a ranking row, in words (empty when it has none)."""
    ev = r.get("side_evidence")
    if not ev:
        return ""
    share = f", share {ev['beta']:.2f} +- {ev['se']:.2f}" if "beta" in ev and "se" in ev else ""
    waived = "; raw held-out test waived" if r.get("raw_test_waived") else ""
    return f" ({ev['verdict']} by {ev.get('what', 'independent evidence')}{share}{waived})"


def _pct(fraction: float | None) -> str:
    """A threshold as a percentage; an infinite one (JSON null) shuts its test."""
    return "infinity (shut)" if fraction is None or not np.isfinite(fraction) else f"{100 * fraction:.1f} %"


def _named_how(r: dict) -> str:
    """Why a significant row was named where the gated test did not name it (empty otherwise)."""
    if r.get("named_on_heldout_alone"):
        return f" (named on the held-out test alone: the training's BIC, {r['delta_bic']:+.1f}, does not support it)"
    if r.get("named_on_raw_evidence"):
        return (f" (named on the raw evidence: raw held-out error {r['heldout_improvement_raw_pct']:+.1f} +- "
                f"{r.get('heldout_improvement_raw_se_pct', 0.0):.1f} % better and BIC {r['delta_bic']:+.1f}, below "
                "the held-out threshold)")
    return ""


SHIFT_SHOWN_Z = 2.0  # a candidate's move of a calibrated parameter by this many of the nominal fit's sigmas is shown


def _shift(r: dict) -> str:
    """A ranking row's largest move of a calibrated parameter, where it is SHIFT_SHOWN_Z sigmas or more."""
    sh = r.get("nominal_shift")
    if not sh or abs(sh["z"]) < SHIFT_SHOWN_Z:
        return ""
    return f"; moved {sh['parameter']} {sh['from']:.4g} -> {sh['to']:.4g} ({sh['z']:+.1f} sigma)"


def _raw_veto(r: dict) -> str:
    """Why a row that passed the threshold and the BIC is not significant (empty otherwise)."""
    return (f" (the raw held-out error is {-r['heldout_improvement_raw_pct']:.1f} % worse)"
            if r.get("vetoed_by_raw_test") else "")


def _shift_notes(ranking: list[dict]) -> str:
    """In words: the candidates the raw test stopped while their fit moved a calibrated parameter far, which is
    what a training part at one operating point leaves loose (docs/synth.md, session 24)."""
    rows = [r for r in ranking if r.get("vetoed_by_raw_test") and _shift(r)]
    if not rows:
        return ""
    items = "".join(
        f"<li><code>{html.escape(r['key'])}</code>: held-out improvement {r['heldout_improvement_pct']:.1f} % "
        f"and BIC {r['delta_bic']:+.1f}, but the raw held-out error is {-r['heldout_improvement_raw_pct']:.1f} % "
        f"worse, and its fit moved <code>{html.escape(r['nominal_shift']['parameter'])}</code> by "
        f"{r['nominal_shift']['z']:+.1f} sigma of the nominal fit.</li>" for r in rows)
    return ("<p>Stopped by the raw held-out test while moving a calibrated parameter:</p><ul>" + items + "</ul>"
            "<p>Such a fit can be right about its effect and still predict the held-out beats worse, when the "
            "training beats leave the moved parameter loose (one set point) and the held-out beats sit elsewhere. "
            "A recording whose training part spans the set points would tell.</p>")


def _bench_checks(alias: dict) -> str:
    """What a bench measurement outside the recording would show of each hypothesis in a tie (the families'
    ``bench_check``), named first; nothing for a diagnosis written before they were kept."""
    checks = alias.get("bench_checks") or {}
    if not checks:
        return ""
    items = "".join(f"<li><code>{html.escape(k)}</code>: {html.escape(v)}</li>" for k, v in checks.items())
    return f"<p>To tell them apart on the bench (advice; the kit does not run these):</p><ul>{items}</ul>"


def fragment(diag: Diagnosis, figure_html: str) -> str:
    """The diagnosis as an HTML fragment around an already-rendered figure tag."""
    d = diag.to_json()
    ch = list(d["fit"]["train_before"])
    descriptions = {c.name: c.description for c in augmentation_classes()}
    parts = [f"<p><b>Recording</b> <code>{html.escape(d['source'])}</code>; nominal model "
             f"<code>{html.escape(d['nominal'])}</code>; {d['fit']['beats']['train']} training beats, "
             f"{d['fit']['beats']['heldout']} held-out beats (from {d['located']['split']['heldout_starts_s']:.1f} s).</p>"]
    verdict = html.escape(d["effect"])
    named = ", ".join(html.escape(e) for e in d["effects"]) or "none"
    parts.append(f"<p><b>Verdict: <code>{verdict}</code></b> (in order: {named}).</p>")
    for al in d["aliases"]:
        parts.append(f"<p>Named <code>{html.escape(al['named'])}</code>; indistinguishable on this recording from "
                     + ", ".join(f"<code>{html.escape(k)}</code>" for k in al["indistinguishable_from"])
                     + f" ({html.escape(al['why'])}).</p>" + _bench_checks(al))
    thr = d["threshold"]
    profiled = bool(thr.get("profiled"))
    parts.append(f"<p>Naming threshold: held-out improvement of the beat-averaged residual"
                 + (" (profiled: only the structure no small change of the calibrated parameters explains)"
                    if profiled else "")
                 + f" above {_pct(thr['heldout_improvement'])}, a lower BIC and a lower raw held-out error "
                 "(where the nominal has independent evidence on a hypothesis: none it contradicts is named, and one "
                 "it supports needs no lower raw error)"
                 + (f"; or, whatever the BIC, a held-out improvement above {_pct(thr['heldout_improvement_alone'])} "
                    "and a raw held-out error not worse" if thr.get("heldout_improvement_alone") is not None
                    and np.isfinite(thr["heldout_improvement_alone"]) else "")
                 + (f"; or, at the first step, a raw held-out improvement whose 95 % lower bound is above "
                    f"{_pct(thr['raw_evidence_lower_bound'])} and a positive held-out improvement, whatever the BIC" if thr.get("raw_evidence_lower_bound") is not None
                    and np.isfinite(thr["raw_evidence_lower_bound"]) else "")
                 + f". {html.escape(thr.get('how', ''))}"
                 + (f" {html.escape(thr['how_raw_evidence'])}" if thr.get("how_raw_evidence") else "") + "</p>")
    if "heldout_improvement_later" in thr:  # null (infinite) shuts a later step
        parts.append(f"<p>At the forward search's later steps: above {_pct(thr['heldout_improvement_later'])}, and "
                     f"{_pct(thr.get('heldout_improvement_alone_later'))} for the held-out test alone. "
                     f"{html.escape(thr.get('how_later', ''))}</p>")
    rows = []
    for c in ch:
        u = d["fit"]["units"][c]
        rows.append([f"{c} ({u})", d["fit"]["train_before"][c], d["fit"]["train_after"][c],
                     d["fit"]["heldout_before"][c], d["fit"]["heldout_after"][c],
                     f"{d['fit']['heldout_rms_change_pct'][c]:+.1f} %",
                     d["fit"]["heldout_beat_averaged_before"][c], d["fit"]["heldout_beat_averaged_after"][c],
                     f"{d['fit']['heldout_beat_averaged_change_pct'][c]:+.1f} %"])
    parts.append("<h3>Fit: residual rms before (nominal) and after (final model)</h3>" + _table(
        rows, ["channel", "train before", "train after", "held-out before", "held-out after", "held-out change",
               "held-out beat-avg before", "beat-avg after", "beat-avg change"]))
    parts.append(figure_html)
    for tag, title in (("before", "Where the nominal's residual is"), ("after", "Where the final residual is")):
        for c, loc in d["located"][tag].items():
            parts.append(f"<h3>{title} ({html.escape(c)})</h3><ul>"
                         + "".join(f"<li>{html.escape(w)}</li>" for w in loc["words"]) + "</ul>")
    if d["unexplained"]:
        for c, u in d["unexplained"].items():
            iv = ", ".join(f"{a:.2f}-{b:.2f}" for a, b in u["phase_intervals_z_gt_3"]) or "spread over the beat"
            parts.append(f"<p><b>Unexplained structure on {html.escape(c)}</b>: held-out chi2 per phase bin "
                         + ("(profiled) " if u.get("profiled") else "") + f"{u['chi2_per_bin']:.1f} (threshold {u['threshold']:.2f}); beat phases with |z| &gt; 3: "
                         f"{html.escape(iv)}.</p>")
    rows = []
    passing = {r["key"] for r in d["ranking"] if r.get("significant")}

    def ties(r: dict) -> str:  # held-out ties; only those that pass the naming tests can share a verdict
        return (" (held-out ties: " + ", ".join(k if k in passing else f"{k}, not significant" for k in r["aliases"])
                + ")") if r["aliases"] else ""

    for r in d["ranking"]:
        if not r.get("applicable", True):
            rows.append([r["family"]] + [""] * (7 if profiled else 6) + ["not applicable: " + r["note"]])
            continue
        pv = "; ".join(f"{k} = {v['value']:.4g} +- {v['sigma']:.2g}" for k, v in r["parameters"].items())
        row = [r["family"], r["variant"], f"{r['heldout_improvement_pct']:.2f} %"]
        if profiled:
            row.append(f"{r['heldout_improvement_unprofiled_pct']:.2f} %")
        raw_se = f" +- {r['heldout_improvement_raw_se_pct']:.2f}" if r.get("heldout_improvement_raw_se_pct") else ""
        rows.append(row + [f"{r['heldout_improvement_raw_pct']:.2f}{raw_se} %", r["delta_aic"], r["delta_bic"],
                           ("yes" if r["significant"] else "no") + _evidence(r) + _named_how(r) + _raw_veto(r),
                           pv + _shift(r) + ties(r)])
    head = ["family", "channel", "held-out improvement (beat-avg" + (", profiled)" if profiled else ")")]
    head += ["beat-avg, not profiled"] if profiled else []
    parts.append("<h3>Ranking of the families against the nominal (first step)</h3>" + _table(
        rows, head + ["held-out improvement (raw, +- its standard error)", "dAIC", "dBIC", "significant",
                      "fitted effect parameters"]) + _shift_notes(d["ranking"]))
    if len(d["forward_search"]) > 1:
        srows = [[s["step"], s["added"] or "(stop: nothing significant)",
                  f"{100 * s['heldout_improvement']:.2f} %" if s.get("heldout_improvement") is not None else ""]
                 for s in d["forward_search"]]
        parts.append("<h3>Forward search</h3>" + _table(srows, ["step", "added", "held-out improvement over "
                                                                                   "the previous model"]))
    if d.get("limits"):
        parts.append(_limits_table(d["limits"], len(d["forward_search"]), bool(d["unexplained"])))
    prow = [[k, v["value"], v["sigma"], v["unit"], v["description"] + (" (at a bound)" if v["at_bound"] else "")]
            for k, v in d["parameters"]["final"].items()]
    parts.append("<h3>Fitted parameters of the final model (1-sigma from the Jacobian, inflated by the "
                 "residual's correlation time)</h3>" + _table(prow, ["parameter", "value", "sigma", "unit", "what"]))
    for e in (e for e in d["effects"] if e in descriptions):
        parts.append(f"<p><b>{html.escape(e)}</b>: {html.escape(descriptions.get(e, ''))}</p>")
    return "\n".join(parts)


def _limits_table(limits: list[dict], n_steps: int, unexplained: bool) -> str:
    """The 95 % bounds on the families not named (verify.diagnose.limits), one row per effect parameter."""
    rows = []
    for b in limits:
        for name, v in b["parameters"].items():
            if v["upper_95"] is None:
                bound = "- (no uncertainty: singular fit)"
            elif v["one_sided"]:
                bound = f"below {_fmt(v['upper_95'])}"
            else:
                bound = f"{_fmt(v['lower_95'])} to {_fmt(v['upper_95'])}"
            rows.append([b["family"], b["variant"], name, f"{_fmt(v['value'])} +- {_fmt(v['sigma'], 2)}", bound,
                         v["unit"], b["step"]])
    last = f" (from step {n_steps}, on top of the named families, where that step fitted them)" if n_steps > 1 else ""
    return ("<h3>What the recording leaves room for: 95 % bounds on the families not named</h3>"
            f"<p>Each family's own fit{last}: a parameter whose physics fixes its sign gets a one-sided upper limit, "
            "any other a two-sided interval. The uncertainty is statistical (the Jacobian's, inflated by the "
            "residual's correlation time); a bias of the nominal is not in it. docs/diagnosis.md gives how often "
            "these bounds held the truth on the synthetic benchmark."
            + (" This recording has structure no family explains, so the nominal is biased here and the bounds "
               "may be too narrow." if unexplained else "") + "</p>"
            + _table(rows, ["family", "channel", "parameter", "fitted +- sigma", "95 % bound", "unit", "step"]))


def page(diag: Diagnosis) -> str:
    """A standalone HTML page with the evidence figure embedded (one file, written atomically by the caller)."""
    import matplotlib.pyplot as plt

    figs = []
    for ch in diag.arrays["channels"]:
        fig = evidence_figure(diag, ch)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
        plt.close(fig)
        img = base64.b64encode(buf.getvalue()).decode("ascii")
        figs.append(f'<figure><img src="data:image/png;base64,{img}" alt="evidence {html.escape(ch)}"><figcaption>'
                    f"Evidence on {html.escape(ch)}: residual beat by beat, phase-binned held-out residual "
                    "before/after, spectra, whiteness and independence with 95 % bands, first held-out beats."
                    "</figcaption></figure>")
    fig_html = "".join(figs)
    from verify.report import _CSS

    return (f"<!doctype html><html><head><meta charset='utf-8'><title>diagnosis: "
            f"{html.escape(diag.source)}</title><style>{_CSS}</style></head><body>"
            f"<h1>Diagnosis</h1>{fragment(diag, fig_html)}</body></html>")


def _rms_finite(x: np.ndarray) -> float:
    """rms of the finite samples, NaN when there are none."""
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")
