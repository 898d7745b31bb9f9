"""`compliance simulate`: run the paper's staircase or any schedule in the closed loop.

``compliance simulate --experiment staircase --out DIR`` (or ``--config FILE``)
writes into DIR, atomically: the recording (``recording.csv`` + ``.json``, or
``--format parquet|tdms``) as the host logger writes it (sensor noise, logger-only
noise and 16-bit DAQ quantisation), ``summary.json`` (per step the set slope and
per beat the regressed systolic/diastolic slopes and the pressure/volume extremes,
plus the issue's goal check) and the analogues of the paper's Figs. 5 and 6.

Also holds the two figure builders the report section reuses. Never: computes
physics (``ref.experiments`` does).
"""

from __future__ import annotations

import argparse
from pathlib import Path

ORDER = 20

EXPERIMENTS = ("staircase", "nonlinear")  # nonlinear: verify/commands/curve.py (issue 9)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run the staircase or a schedule file in the closed loop")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--experiment", choices=EXPERIMENTS, help="a built-in experiment")
    g.add_argument("--config", metavar="FILE", help="a schedule file (.toml or .json, see ref/schedule.py)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--format", choices=("csv", "parquet", "tdms"), default="csv", help="recording format")
    p.add_argument("--seed", type=int, default=None, help="override the schedule's noise seed")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ref.atomic import check_out_dir

    check_out_dir(args.out)  # before the run, not after it
    if args.experiment == "nonlinear":
        from verify.commands.curve import write_experiment

        return write_experiment(args.out, fmt=args.format, figures=not args.no_figures, seed=args.seed)
    from dataclasses import replace

    from ref.atomic import atomic_dir
    from ref.experiments import analyse_recording, run_schedule, staircase_schedule, summary_json
    from ref.recording import write_recording
    from ref.schedule import load_schedule
    from verify.commands import check_seed

    sch = staircase_schedule() if args.experiment else load_schedule(args.config)
    if args.seed is not None:
        sch = replace(sch, seed=check_seed(args.seed))
    res = run_schedule(sch)
    rec = res.recording()
    analysis = analyse_recording(rec, sch.bench, sch.curve_kind_at)
    sidecar = {"format": "compliance-recording/1", "sample_rate_hz": sch.bench.logger.sample_rate_Hz,
               **sch.sidecar(), "notes": "simulated by compliance-kit (nominal plant, float reference controller)"}
    sidecar["simulation"].update(res.sidecar_extra)
    out = Path(args.out)
    with atomic_dir(out) as stage:
        write_recording(rec, sidecar, stage / f"recording.{args.format}")
        from ref.atomic import write_json

        write_json(stage / "summary.json", summary_json(analysis, sch))
        if not args.no_figures:
            figure_timeseries(rec, analysis).savefig(stage / "fig5_pressure_flow_slopes.png", dpi=110,
                                                     bbox_inches="tight")
            figure_pv(rec, analysis, sch.bench).savefig(stage / "fig6_pv_loops.png", dpi=110, bbox_inches="tight")
    g = analysis["goal"]
    print(f"simulated {sch.duration_s:g} s ({sch.source}); goal {'PASSED' if g['passed'] else 'NOT MET'}: "
          f"worst slope error {100 * g['worst_slope_error_rel']:.2f} % over {g['judged_beats']} judged beats"
          + ("" if g["passed"] else f"; {len(g['failures'])} failure(s), first: {g['failures'][0]}"
             if g["failures"] else ""))
    print(f"written: {out}/recording.{args.format}, summary.json" + ("" if args.no_figures else ", figures"))
    return 0


def _beats(analysis: dict):
    for st in analysis["steps"]:
        for b in st["beats"]:
            yield st, b


def figure_timeseries(rec, analysis: dict):
    """Fig. 5 analogue: fluid pressure, inflow, and the regressed slopes against the set points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = rec["t_s"].to_numpy()
    fig, ax = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    ax[0].plot(t, rec["p_fluid_mmHg"], lw=0.6, color="k")
    ax[0].axhspan(50, 250, color="g", alpha=0.06)
    ax[0].set_ylabel("fluid pressure (mmHg)")
    ax[1].plot(t, rec["q_in_Lmin"], lw=0.6, color="k")
    ax[1].set_ylabel("inflow (L/min)")
    ax[2].step(t, rec["slope_mL_per_mmHg"], where="post", color="0.4", lw=1.5, label="set point")
    ts = [b["onset_s"] for _, b in _beats(analysis)]
    ax[2].plot(ts, [b["systolic_slope"] for _, b in _beats(analysis)], "o", ms=4, mfc="none", label="systolic")
    ax[2].plot(ts, [b["diastolic_slope"] for _, b in _beats(analysis)], "s", ms=3, label="diastolic")
    sl = [st["set_slope"] for st in analysis["steps"]]
    if sl:
        ax[2].set_ylim(max(0.0, min(sl) - 0.4), max(sl) + 0.4)
    ax[2].set_ylabel("compliance (mL/mmHg)")
    ax[2].set_xlabel("time (s)")
    ax[2].legend(loc="upper left", fontsize=8)
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle("Closed-loop staircase: pressure, flow, regressed slope vs set point (cf. paper Fig. 5)")
    fig.tight_layout()
    return fig


def figure_pv(rec, analysis: dict, bench=None):
    """Fig. 6 analogue: PV loops, the set-point lines, and the per-beat regression segments."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ref.bench_params import BENCH
    from ref.membrane import volume_coordinate_mL

    bench = bench or BENCH
    p = rec["p_fluid_mmHg"].to_numpy()
    v = np.asarray(volume_coordinate_mL(rec["w_mm"].to_numpy(), bench.membrane))
    fig, ax = plt.subplots(figsize=(8, 6.5))
    ax.plot(p, v, lw=0.4, color="k")
    pp = np.linspace(0, 260, 521)
    p_top = float(np.nanmax(p)) if p.size else 150.0
    for st in analysis["steps"]:
        if st["set_slope"] > 0:
            vv = np.clip(st["intercept_mL"] + st["set_slope"] * pp, 50, 300)
            ax.plot(pp, vv, "--", color="tab:blue", lw=1)
            p_lab = min(p_top + 5, (295 - st["intercept_mL"]) / st["set_slope"])
            ax.text(p_lab, st["intercept_mL"] + st["set_slope"] * p_lab + 4, f"{st['set_slope']:g}",
                    color="tab:blue", fontsize=9, ha="center")
    for _, b in _beats(analysis):
        for key in ("systolic_fit", "diastolic_fit"):
            s, c, lo, hi = b[key]
            if np.isfinite(s):
                ax.plot([lo, hi], [s * lo + c, s * hi + c], color="0.6", lw=2, alpha=0.6)
    ax.set_xlim(0, max(160.0, float(np.nanmax(p)) + 10))
    ax.set_ylim(max(0.0, float(np.nanmin(v)) - 20), min(400.0, float(np.nanmax(v)) + 20))
    ax.set_xlabel("fluid pressure (mmHg)")
    ax.set_ylabel("volume V (mL)")
    ax.grid(alpha=0.3)
    ax.set_title("PV loops with set-point curves (dashed) and regression segments (grey) (cf. paper Fig. 6)")
    return fig
