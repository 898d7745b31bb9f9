"""`compliance tune`: tune Kp and Ki on the nominal plant under the firmware's constraints; the update-rate study.

    compliance tune --out DIR [--quick] [--seed S] [--no-rate]

Writes DIR/tune.json (paper's and tuned gains: tracking rms/max, settling in beats, margins of
the linearised loop at every operating point, robustness over the bench's (estimate)
parameters, every candidate tried), DIR/update_rate.json (50 Hz .. 2 kHz with the paper's
gains) and the figures DIR/fig_*.png, all atomically (a failed run leaves DIR as it was).
Default run: a few minutes on 2 cores; --quick: under a minute.
Never: computes anything itself (``verify.tuning``, ``verify.update_rate``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ORDER = 81


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tune", help="tune the PI (Kp, Ki) on the model within the firmware's formats; update-rate study")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created or replaced)")
    p.add_argument("--quick", action="store_true", help="coarse search, 3 operating points (under a minute)")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default 0; the same for every candidate)")
    p.add_argument("--no-rate", action="store_true", help="skip the update-rate study")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    import io
    import json

    from ref.atomic import atomic_dir, check_out_dir
    from verify import tuning, update_rate
    from verify.commands import check_seed

    check_out_dir(args.out)  # before the search, not after it
    check_seed(args.seed)

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    res = tuning.tune(quick=args.quick, seed=args.seed, log=log)
    rate = None if args.no_rate else update_rate.study(quick=args.quick, seed=args.seed)
    out = Path(args.out)
    with atomic_dir(out) as staging:
        (staging / "tune.json").write_text(json.dumps(res, indent=1, allow_nan=False), encoding="utf-8")
        figs = tuning.figures(res)
        if rate is not None:
            (staging / "update_rate.json").write_text(json.dumps(rate, indent=1, allow_nan=False), encoding="utf-8")
            figs.append(update_rate.figure(rate))
        for fig, name, _caption in figs:
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
            (staging / f"fig_{name}.png").write_bytes(buf.getvalue())
            import matplotlib.pyplot as plt

            plt.close(fig)
    p, t = res["paper"], res["tuned"]
    fmt = ("{:<6} Kp {:8.2f} mV/mL (Q8.7 {:6d})  Ki {:8.2f} mV/(mL s) (Ki*Ts Q0.15 {:6d})  rms mean {:5.2f} / "
           "worst {:5.2f} mL  max {:5.2f} mL  settling <= {} beats  GM {:5.1f} dB  PM {:5.1f} deg")
    for name, e in (("paper", p), ("tuned", t)):
        g = e["gains"]
        print(fmt.format(name, g["kp_mV_per_mL"], g["kp_q8_7"], g["ki_mV_per_mL_s"], g["ki_q0_15"], e["mean_rms_e_mL"],
                         e["worst_rms_e_mL"], e["worst_max_e_mL"], e["worst_settling_beats"], e["min_gm_dB"] or 0.0,
                         e["min_pm_deg"] or 0.0))
    for name in ("paper", "tuned"):
        b = res["bit_exact"][name]
        print(f"bit-exact model in the loop ({name}): mean rms {b['mean_rms_e_mL']:.2f} mL, mean slope error "
              f"{100 * b['mean_slope_err_rel']:.1f} %, settling <= {b['worst_settling_beats']} beats")
    for name in ("paper", "tuned"):
        r = res["robustness"][name]
        print(f"robustness ({name}, {r['n']} perturbed plants): worst rms {r['worst_rms_e_mL']:.2f} mL, "
              f"min GM {r['min_gm_dB']:.1f} dB, min PM {r['min_pm_deg']:.1f} deg, all stable: {r['all_stable']}")
    if rate is not None:
        print(f"update rate: tracking holds down to {rate['min_rate_tracking_Hz']} Hz; the linearised loop is stable "
              f"down to {rate['min_rate_Hz']} Hz, keeps GM >= 6 dB down to {rate['min_rate_gm_Hz']} Hz and "
              f"GM >= 6 dB with PM >= 30 deg down to {rate['min_rate_margins_Hz']} Hz (paper's 500 Hz adequate: {rate['paper_rate_ok']})")
    print(f"wrote {out}/tune.json in {res['runtime_s']} s")
    return 0
