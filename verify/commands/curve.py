"""`compliance curve check|frames|experiment`: set-point curve files, their host frames, the nonlinear experiment.

* ``check FILE``: a curve file (JSON curve spec of any kind in
  ``ref.setpoint_curves``, or CSV ``p_mmHg,v_mL`` points) checked entry by entry
  (``ref.curve_table_check``): prints the 65 table entries with pressure, exact
  mL, Q9.6 and the entry's rounding error; a refused curve exits 2 with the
  KitError naming the entry and why.
* ``frames FILE [--out F] [--as-table]``: the exact host frames that load it, one
  frame a line in hex (``golden.protocol``): SET_CURVE for a linear curve (the
  firmware fills the table itself) unless ``--as-table``; TABLE_BEGIN, 65 x
  TABLE_ENTRY, TABLE_COMMIT otherwise.
* ``experiment --out DIR [--quick]``: ``ref.experiment_nonlinear`` (firmware
  model with table loads through the frames, and the float reference), writing
  the recordings, ``summary.json`` and three figures into DIR atomically.

Also holds ``firmware_link`` (wires the integer model and the frame encoder into
``ref``'s experiment), ``write_experiment`` (for ``compliance simulate``) and the
figure builders the report section reuses. Never: computes physics or checks
curves itself (``ref`` does).
"""

from __future__ import annotations

import argparse
from pathlib import Path

ORDER = 45

QUICK_BEATS = 4
FULL_BEATS = 10


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("curve", help="check a set-point curve file, print its host frames, run the nonlinear "
                                     "curve experiment")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])  # replaced by the action's own func
    csub = p.add_subparsers(dest="curve_command", metavar="ACTION")
    csub.required = True
    c = csub.add_parser("check", help="validate a curve file; print its 65 Q9.6 table entries")
    c.add_argument("file", help="curve file: .json (any curve kind) or .csv (header p_mmHg,v_mL)")
    c.add_argument("--json", action="store_true", help="print the result as one JSON object")
    c.set_defaults(func=_check)
    f = csub.add_parser("frames", help="the exact host frames (hex) that load a curve file")
    f.add_argument("file", help="curve file: .json or .csv")
    f.add_argument("--out", metavar="F", help="write the frames to F (one frame a line, hex) instead of stdout")
    f.add_argument("--as-table", action="store_true",
                   help="load a linear curve as a table too (default: SET_CURVE, the firmware fills it)")
    f.set_defaults(func=_frames)
    e = csub.add_parser("experiment", help="linear 1.2 -> arctan -> exponential in the closed loop, firmware "
                                           "model with table loads and float reference")
    e.add_argument("--out", required=True, metavar="DIR", help="output folder")
    e.add_argument("--quick", action="store_true", help=f"{QUICK_BEATS} beats per curve instead of {FULL_BEATS}")
    e.add_argument("--format", choices=("csv", "parquet", "tdms"), default="csv", help="recording format")
    e.add_argument("--seed", type=int, default=None, help="override the noise seed")
    e.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    e.set_defaults(func=_experiment)


# ---- check / frames --------------------------------------------------------------------------
def check_file(path: str | Path):
    """(curve, CurveTable) of a curve file, or KitError (file, entry, reason)."""
    from ref.curve_table_check import check_curve_table
    from ref.setpoint_curves import load_curve_file

    curve = load_curve_file(path)
    return curve, check_curve_table(curve, source=path)


def entries_rows(tab) -> list[dict]:
    return [{"entry": e.index, "code": e.code, "p_mmHg": round(e.p_mmHg, 3), "v_mL": round(e.v_exact_mL, 4),
             "q9_6": e.q9_6, "v_q9_6_mL": e.v_q_mL, "rounding_mL": round(e.rounding_mL, 5),
             "clipped": e.clipped} for e in tab.entries]


def _check(args: argparse.Namespace) -> int:
    import json

    from ref.curve_table_check import LOADED_BY_SET_CURVE, interpolation_error_mL

    curve, tab = check_file(args.file)
    interp = None if tab.loaded_by == LOADED_BY_SET_CURVE else interpolation_error_mL(curve, tab.q9_6)
    if args.json:
        print(json.dumps({"file": str(args.file), "curve": curve.to_dict(), "loaded_by": tab.loaded_by,
                          "entries": entries_rows(tab), "max_rounding_mL": tab.max_rounding_mL,
                          "interpolation_error": interp}))
        return 0
    print(f"{args.file}: {curve.kind} curve, accepted; loaded by {tab.loaded_by}")
    print(f"  {curve.formula}")
    print(f"{'entry':>5} {'code':>5} {'p (mmHg)':>9} {'exact (mL)':>11} {'Q9.6':>6} {'table (mL)':>11} "
          f"{'rounding (mL)':>14}")
    for e in tab.entries:
        note = "  clipped (outside the operating pressures)" if e.clipped and tab.loaded_by != LOADED_BY_SET_CURVE \
            else ("  beyond 50-300 mL: clamped after interpolation" if e.clipped else "")
        print(f"{e.index:>5} {e.code:>5} {e.p_mmHg:>9.2f} {e.v_exact_mL:>11.4f} {e.q9_6:>6} {e.v_q_mL:>11.4f} "
              f"{e.rounding_mL:>+14.5f}{note}")
    print(f"max |rounding| over the unclipped entries: {tab.max_rounding_mL:.5f} mL "
          f"(half an LSB is {0.5 / 64:.5f} mL"
          + ("; the firmware's own fill uses the Q4.12 slope and the Q9.6 pressure of each entry, so it can "
             "exceed that)" if tab.loaded_by == LOADED_BY_SET_CURVE else ")"))
    if interp is not None:
        print(f"interpolated table vs exact curve over 50-250 mmHg: max {interp['max_abs_mL']:.3f} mL at "
              f"{interp['at_mmHg']:.1f} mmHg, rms {interp['rms_mL']:.3f} mL")
    return 0


def curve_frames(curve, tab, as_table: bool = False) -> list[bytes]:
    """The host frames that load ``curve``: SET_CURVE for a linear curve (unless ``as_table``), else
    TABLE_BEGIN, 65 x TABLE_ENTRY, TABLE_COMMIT of its checked table."""
    from golden.protocol import encode_set_curve, encode_table_load
    from ref.setpoint_curves import LinearCurve

    if isinstance(curve, LinearCurve):
        if not as_table:
            return [encode_set_curve(curve.slope_q4_12(), curve.intercept_q9_6(), q=True)]
        return encode_table_load([int(x) for x in curve.table_q9_6()])  # clipped: a loaded table is 50-300 mL
    return encode_table_load([int(x) for x in tab.q9_6])


def _frames(args: argparse.Namespace) -> int:
    from ref.atomic import check_out_file, write_text

    if args.out:
        check_out_file(args.out)
    curve, tab = check_file(args.file)
    frames = curve_frames(curve, tab, args.as_table)
    text = "".join(b.hex(" ") + "\n" for b in frames)
    if args.out:
        write_text(args.out, text)
        print(f"written {args.out}: {len(frames)} frame(s), {sum(len(b) for b in frames)} bytes")
    else:
        print(text, end="")
    return 0


# ---- the experiment --------------------------------------------------------------------------
def firmware_link():
    """The integer model and the host frame encoder, for ``ref.experiment_nonlinear``."""
    from golden.protocol import encode_table_load
    from ref.experiment_nonlinear import FirmwareLink
    from verify.model_runtime import model_plug

    return FirmwareLink(model_plug=model_plug, encode_table_load=encode_table_load)


def run(quick: bool = False, seed: int | None = None):
    from ref.experiment_nonlinear import run_experiment

    return run_experiment(firmware_link(), QUICK_BEATS if quick else FULL_BEATS, 2 if quick else 3, seed=seed)


def _sidecar(exp, which: str) -> dict:
    from ref.experiments import staircase_schedule
    from ref.recording import FORMAT_ID

    r = exp.model if which == "model" else exp.float_ref
    sch = staircase_schedule()
    sc = {"format": FORMAT_ID, "sample_rate_hz": r.result.bench.logger.sample_rate_Hz, **sch.sidecar()}
    sc["simulation"] = {**sc["simulation"], "schedule": "builtin:nonlinear (ref/experiment_nonlinear.py)",
                        "seed": r.result.seed, "duration_s": len(r.phases) * exp.beats_per_phase
                        * r.result.bench.loop.beat_period_s, **r.result.sidecar_extra}
    sc["set_point_curves"] = [{"t_s": ph.t_start_s, **ph.curve.to_dict()} for ph in r.phases]
    sc["notes"] = ("simulated by compliance-kit: nominal plant, " +
                   ("the bit-exact integer firmware model; nonlinear curves loaded as Q9.6 tables through "
                    "TABLE_BEGIN/ENTRY/COMMIT frames" if which == "model" else
                    "the float reference controller on the exact curves") +
                   "; slope/intercept columns: the host's setting (a loaded curve as its 50-250 mmHg secant "
                   "slope and V(0))")
    return sc


def write_experiment(out: str | Path, quick: bool = False, fmt: str = "csv", figures: bool = True,
                     seed: int | None = None) -> int:
    """Run the experiment and write DIR atomically; prints a summary. ``compliance simulate`` calls this."""
    from ref.atomic import atomic_dir, check_out_dir, write_json
    from ref.recording import write_recording
    from verify.commands import check_seed

    check_out_dir(out)  # before the experiment, not after it
    if seed is not None:
        check_seed(seed)
    exp = run(quick, seed)
    out = Path(out)
    with atomic_dir(out) as stage:
        write_recording(exp.model.result.recording(), _sidecar(exp, "model"), stage / f"recording.{fmt}")
        write_recording(exp.float_ref.result.recording(), _sidecar(exp, "float"),
                        stage / f"recording_float_reference.{fmt}")
        write_json(stage / "summary.json", exp.summary)
        if figures:
            for name, fig in (("fig_pv_loops_nonlinear", figure_pv(exp)),
                              ("fig_tracking_error_vs_pressure", figure_error(exp)),
                              ("fig_timeseries_nonlinear", figure_timeseries(exp))):
                fig.savefig(stage / f"{name}.png", dpi=110, bbox_inches="tight")
                import matplotlib.pyplot as plt

                plt.close(fig)
    for ph in exp.summary["phases"]:
        m = ph["firmware_model"]
        print(f"{ph['name']}: {m['judged_beats']} judged beats; tracking error (recorded) rms "
              f"{m['error_recorded']['rms_mL']:.2f} mL, max {m['error_recorded']['max_abs_mL']:.2f} mL; read-back "
              f"vs curve's own slope worst {100 * m['worst_along_curve_rel']:.2f} %, vs local dV/dP worst "
              f"{100 * m['worst_rel_err_vs_local']:.2f} %; tolerance "
              f"{'met' if m['tracking_within_tolerance'] else 'NOT met'}")
    loads = exp.summary["table_loads"]
    print(f"table loads: {len(loads)}, active table == loaded table: "
          f"{all(x['active_table_equals_loaded'] for x in loads)}, bad replies: {exp.summary['bad_replies']}")
    print(f"written: {out}/recording.{fmt}, recording_float_reference.{fmt}, summary.json"
          + ("" if not figures else ", figures"))
    return 0


def _experiment(args: argparse.Namespace) -> int:
    return write_experiment(args.out, args.quick, args.format, not args.no_figures, args.seed)


# ---- figures ---------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _pv(run):
    import numpy as np

    from ref.membrane import volume_coordinate_mL

    rec = run.result.recording()
    return (rec["t_s"].to_numpy(), rec["p_fluid_mmHg"].to_numpy(),
            np.asarray(volume_coordinate_mL(rec["w_mm"].to_numpy(), run.result.bench.membrane)))


def _table_points(curve):
    import numpy as np

    from ref.setpoint_curves import LinearCurve, table_pressures_mmHg

    q = curve.firmware_table_q9_6() if isinstance(curve, LinearCurve) else curve.table_q9_6()
    return table_pressures_mmHg(), np.clip(q / 64.0, 50.0, 300.0)


def figure_pv(exp):
    """PV loops of each phase (firmware model, recorded) against the curve and its 65 table points."""
    import numpy as np

    plt = _plt()
    t, p, v = _pv(exp.model)
    _, pf, vf = _pv(exp.float_ref)
    am = exp.analysis_model["phases"]
    fig, axs = plt.subplots(1, len(am), figsize=(5.0 * len(am), 5.0), squeeze=False)
    for ax, ph, a in zip(axs[0], exp.model.phases, am):
        judged = [b for b in a["beats"] if b["index_in_phase"] >= 1]
        for b in judged:
            s = slice(*b["samples"])
            ax.plot(pf[s], vf[s], lw=0.5, color="tab:orange", alpha=0.6)
            ax.plot(p[s], v[s], lw=0.5, color="k")
        if judged:
            lo = min(b["p_min_mmHg"] for b in judged) - 15
            hi = max(b["p_max_mmHg"] for b in judged) + 15
        else:
            lo, hi = 40.0, 160.0
        pp = np.linspace(lo, hi, 400)
        ax.plot(pp, ph.curve.v_set_mL(pp), "--", color="tab:blue", lw=1.2, label="set-point curve (exact)")
        tp, tv = _table_points(ph.curve)
        m = (tp >= lo) & (tp <= hi)
        ax.plot(tp[m], tv[m], "o", ms=4, mfc="none", color="tab:red", label="65-entry Q9.6 table")
        ax.plot([], [], color="k", lw=0.8, label="firmware model (recorded)")
        ax.plot([], [], color="tab:orange", lw=0.8, label="float reference (recorded)")
        ax.set_xlim(lo, hi)
        ax.set_title(ph.name, fontsize=10)
        ax.set_xlabel("fluid pressure (mmHg)")
        ax.grid(alpha=0.3)
    axs[0][0].set_ylabel("volume V (mL)")
    axs[0][0].legend(fontsize=7, loc="upper left")
    fig.suptitle("PV loops against the set-point curves (beats from the 2nd of each curve)")
    fig.tight_layout()
    return fig


def figure_error(exp):
    """Tracking error along the curve: V - V_set(P) against P, raw (true signals) and binned means."""
    import numpy as np

    plt = _plt()
    am, af = exp.analysis_model["phases"], exp.analysis_float["phases"]
    tm = exp.model.result.logger_truth
    pt, vt = tm["p_fluid_mmHg"].to_numpy(), tm["v_true_mL"].to_numpy()
    fig, axs = plt.subplots(1, len(am), figsize=(5.0 * len(am), 4.2), squeeze=False, sharey=True)
    for ax, ph, a, b in zip(axs[0], exp.model.phases, am, af):
        judged = [x for x in a["beats"] if x["index_in_phase"] >= 1]
        if judged:
            idx = np.concatenate([np.arange(*x["samples"]) for x in judged])
            ax.plot(pt[idx], vt[idx] - ph.curve.v_set_mL(pt[idx]), ",", color="0.6", alpha=0.5)
        for res, col, lab in ((a, "k", "firmware model"), (b, "tab:orange", "float reference")):
            bins = res.get("error_by_pressure") or []
            pc = [0.5 * (x["p_lo_mmHg"] + x["p_hi_mmHg"]) for x in bins]
            ax.plot(pc, [x["recorded"]["mean_mL"] for x in bins], "-o", ms=3, color=col,
                    label=f"{lab}: mean (recorded)")
            ax.plot(pc, [x["recorded"]["rms_mL"] for x in bins], ":", color=col, label=f"{lab}: rms (recorded)")
        ax.axhline(0, color="tab:blue", lw=0.8)
        ax.set_title(ph.name, fontsize=10)
        ax.set_xlabel("fluid pressure (mmHg)")
        ax.grid(alpha=0.3)
    axs[0][0].set_ylabel("V - V_set(P) (mL)")
    axs[0][0].legend(fontsize=7)
    fig.suptitle("Tracking error along the curve (grey: every true sample; lines: 10 mmHg bins of the recording)")
    fig.tight_layout()
    return fig


def figure_timeseries(exp):
    """Pressure, volume against the set point, the error, and the per-beat read-back vs the local slope."""
    plt = _plt()
    t, p, v = _pv(exp.model)
    fig, ax = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    vset = t * 0.0
    starts = [ph["t_start_s"] for ph in exp.analysis_model["phases"]] + [float("inf")]
    for i, ph in enumerate(exp.model.phases):
        m = (t >= starts[i]) & (t < starts[i + 1])
        vset[m] = ph.curve.v_set_mL(p[m])
    ax[0].plot(t, p, lw=0.5, color="k")
    ax[0].set_ylabel("p_fluid (mmHg)")
    ax[1].plot(t, v, lw=0.5, color="k", label="V (recorded)")
    ax[1].plot(t, vset, lw=0.5, color="tab:blue", label="V_set(P)")
    ax[1].set_ylabel("volume (mL)")
    ax[1].legend(fontsize=7, loc="upper right")
    ax[2].plot(t, v - vset, lw=0.4, color="k")
    ax[2].set_ylim(-12, 12)  # the switch transients (the volume jumps to the new curve) run off the axis
    ax[2].set_ylabel("V - V_set(P) (mL)")
    for res, mk, col in ((exp.analysis_model, "o", "k"), (exp.analysis_float, "x", "tab:orange")):
        for ph in res["phases"]:
            for b in ph["beats"]:
                for seg, mfc in (("systole", "none"), ("diastole", col)):
                    ax[3].plot(b["onset_s"], b[seg]["slope"], mk, ms=4, mfc=mfc, color=col)
    for ph in exp.analysis_model["phases"]:
        ts = [b["onset_s"] for b in ph["beats"]]
        ax[3].plot(ts, [b["local_slope_at_mean_p"] for b in ph["beats"]], "_", ms=14, color="tab:blue")
    ax[3].plot([], [], "o", mfc="none", color="k", label="systolic read-back (model)")
    ax[3].plot([], [], "o", color="k", label="diastolic read-back (model)")
    ax[3].plot([], [], "x", color="tab:orange", label="float reference")
    ax[3].plot([], [], "_", ms=14, color="tab:blue", label="dV/dP at the beat's mean pressure")
    ax[3].legend(fontsize=7, loc="upper left", ncol=2)
    ax[3].set_ylabel("compliance (mL/mmHg)")
    ax[3].set_xlabel("time (s)")
    for a in ax:
        for s in starts[1:-1]:
            a.axvline(s, color="tab:red", lw=0.8, alpha=0.6)
        a.grid(alpha=0.3)
    fig.suptitle("Nonlinear-curve experiment, firmware model (red lines: a new table takes effect)")
    fig.tight_layout()
    return fig
