"""`compliance budget`: the rounding error budget (Monte Carlo + analytic), budget.json and figures.

    compliance budget --out DIR [--quick] [--workers N] [--dask ADDRESS] [--seeds N]

Writes ``DIR/budget.json`` (schema below), ``DIR/budget.html`` (the report fragment)
and its PNG figures (per-source bars, float vs fixed PV loops, the operating map, the
word-length trade). Long sweeps print one line per finished run with an ETA on
stderr and run on a process pool (``--workers``, default 2) or on a Dask cluster
(``--dask tcp://host:8786``). ``--quick`` is the CI / report size (about a minute).

budget.json: ``schema``, ``quick``, ``seeds``, ``wall_time_s``, ``sources`` (name ->
description), ``per_source[source][op]`` = per step ``{set_slope, slope_err_sys_mL_per_mmHg,
slope_err_dia_mL_per_mmHg, vol_rms_mL}`` (the source alone on the float controller, mean
over seeds) plus ``..._ci95``, ``removal`` (fixed minus fixed-without-it) and ``resolvable``;
``total[op]`` (fixed - float) and ``interaction[op]``; ``contributions`` (everything, with
intervals); ``analytic`` (white-noise predictions vs Monte Carlo, the agreement factor);
``biases`` (exact deterministic terms); ``limit_cycles``; ``map``; ``trade``; ``nonlinear``.

Never: computes the budget itself (``verify.budget``, ``verify.budget_analytic`` do).
"""

from __future__ import annotations

import argparse

from ref.errors import KitError

ORDER = 50
SCHEMA = "compliance-kit/budget/1"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("budget", help="rounding error budget of the fixed-point datapath (budget.json + figures)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (written atomically)")
    p.add_argument("--quick", action="store_true", help="CI/report size: fewer seeds, beats and grid points")
    p.add_argument("--workers", default="2", metavar="N", help="worker processes (default 2)")
    p.add_argument("--dask", default=None, metavar="ADDRESS", help="run the sweeps on this Dask scheduler")
    p.add_argument("--seeds", default=None, metavar="N", help="noise seeds (default 5, quick 3)")
    p.set_defaults(func=_run)


def _int_arg(text: str, name: str, lo: int, hi: int) -> int:
    try:
        x = int(text)
    except (TypeError, ValueError):
        raise KitError("not an integer", field=name, value=text) from None
    if not lo <= x <= hi:
        raise KitError(f"must lie in {lo}..{hi}", field=name, value=text)
    return x


def check_dask(address: str) -> None:
    """A reachable scheduler, or KitError (exit 2) naming the address."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise KitError("dask.distributed is not installed (pip install 'dask[distributed]')", field="--dask",
                       value=address) from None
    try:
        with Client(address, timeout="5s"):
            pass
    except Exception as exc:  # OSError / TimeoutError / ValueError for a bad address
        raise KitError(f"cannot reach the Dask scheduler ({type(exc).__name__}: {exc})", field="--dask",
                       value=address) from None


def _run(args: argparse.Namespace) -> int:
    import time

    from ref.atomic import check_out_dir

    workers = _int_arg(args.workers, "--workers", 1, 256)
    seeds_n = _int_arg(args.seeds, "--seeds", 2, 50) if args.seeds is not None else (3 if args.quick else 5)
    if args.dask:
        check_dask(args.dask)
    out = check_out_dir(args.out)  # before the budget's runs, not after them
    t0 = time.time()
    budget = compute_budget(quick=args.quick, seeds=list(range(seeds_n)), workers=workers, dask_address=args.dask)
    budget["wall_time_s"] = time.time() - t0
    write_outputs(budget, out)
    import sys

    print(f"compliance budget: wrote {out / 'budget.json'} in {budget['wall_time_s']:.1f} s", file=sys.stderr)
    return 0


def write_outputs(budget: dict, out) -> None:
    from ref.atomic import atomic_dir
    from verify.report import ReportContext
    from verify.sections.s50_budget import render

    with atomic_dir(out) as staging:
        ctx = ReportContext(out_dir=staging, quick=bool(budget.get("quick")))
        html = render(budget, ctx)
        (staging / "budget.html").write_text(html, encoding="utf-8")
        import json

        (staging / "budget.json").write_text(json.dumps(_clean(budget), indent=1, allow_nan=False), encoding="utf-8")


def _clean(x):
    """JSON without NaN: NaN/inf -> null, numpy scalars -> Python."""
    import math

    import numpy as np

    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def compute_budget(quick: bool, seeds: list[int], workers: int = 2, dask_address: str | None = None,
                   progress=None, tiny: bool = False) -> dict:
    """All runs in one sweep, then the tables. ``tiny``: a smoke-test size (tests only)."""
    import numpy as np

    from ref import hybrid_controller as H
    from verify import budget as B
    from verify import budget_analytic as A

    stair = B.staircase(beats_per_step=5 if quick else 10)
    if tiny:
        stair = B.OperatingPoint("staircase", slopes=(0.8, 2.0), beats_per_step=3)
    variants = B.budget_variants()
    jobs = B.jobs_for([stair], variants, seeds, keep_pv=lambda v, s: s == seeds[0] and v.name in ("float", "fixed"))
    n_budget = len(jobs)
    jobs += A.injection_jobs(stair, seeds)
    n_inj = len(jobs)
    grid = B.grid_points(quick)[:2] if tiny else B.grid_points(quick)
    map_seeds = seeds[:2]
    jobs += B.jobs_for(grid, [B.Variant("float", "float"), B.Variant("fixed", "int")], map_seeds)
    n_map = len(jobs)
    trade = B.trade_variants()
    if quick:  # CHOICE (quick): the alternatives one of each kind
        trade = [trade[i] for i in (0, 1, 3, 7, 8, 10)]
    if tiny:
        trade = trade[:2]
    # CHOICE (quick): the trade and the nonlinear curves on the first two seeds only
    side_seeds = seeds[:2] if quick else seeds
    jobs += B.jobs_for([stair], [v for v, _ in trade], side_seeds)
    n_trade = len(jobs)
    nl_ops = [B.OperatingPoint(c, slopes=(0.0,), curve=c, beats_per_step=6 if quick else 10)
              for c in (("arctan",) if tiny else ("arctan", "exponential"))]
    nl_vars = [B.Variant("float", "float"), B.Variant("fixed", "int"),
               B.Variant("float+sp_table_res", "hybrid", H.Q_SP_RES),
               B.Variant("float+sp_table_entry", "hybrid", H.Q_SP_ENTRY),
               B.Variant("float+sp_table", "hybrid", H.Q_SP_RES | H.Q_SP_ENTRY),
               B.Variant("fixed-sp_table", "hybrid", H.ALL & ~(H.Q_SP_RES | H.Q_SP_ENTRY))]
    jobs += B.jobs_for(nl_ops, nl_vars, side_seeds)
    n_nl = len(jobs)
    lc_vars = [B.Variant("float", "float"), B.Variant("fixed", "int")] + \
        [B.Variant(f"fixed-{s}", "hybrid", H.ALL & ~H.SOURCE_BITS[s]) for s in B.ROUNDING_SOURCES] + \
        [B.Variant(f"float+{s}", "hybrid", H.SOURCE_BITS[s]) for s in B.ROUNDING_SOURCES]
    if quick:  # float, fixed and fixed without the deflection ADC (the one that matters there)
        lc_vars = [lc_vars[0], lc_vars[1], lc_vars[2 + B.ROUNDING_SOURCES.index("adc_defl")]]
    lc_dur = 20.0 if quick else 40.0
    if tiny:
        lc_vars, lc_dur = lc_vars[:2], 4.0
    jobs += [("lc", v, 0, {"noise": False, "duration_s": lc_dur}) for v in lc_vars]
    jobs += [("lc", v, 0, {"noise": True, "duration_s": lc_dur}) for v in lc_vars[:2]]
    res = B.run_many(jobs, workers=workers, dask_address=dask_address, progress=progress)

    budget_res = res[:n_budget]
    inj_res = res[n_budget:n_inj]
    map_res = res[n_inj:n_map]
    trade_res = res[n_map:n_trade]
    nl_res = res[n_trade:n_nl]
    lc_res = res[n_nl:]
    contrib = B.contributions(budget_res)
    out: dict = {"schema": SCHEMA, "quick": quick, "seeds": seeds, "sources": dict(H.SOURCE_TEXT),
                 "operating_points": {"staircase": {"slopes": list(stair.slopes), "intercept_mL": stair.intercept_mL,
                                                    "rate_bpm": stair.rate_bpm, "systole_fraction": stair.systole_fraction,
                                                    "stroke_mL": stair.stroke_mL, "beats_per_step": stair.beats_per_step}},
                 "contributions": contrib}
    # the flat per-source table
    per_source: dict = {}
    total: dict = {}
    inter: dict = {}
    for op, steps in contrib.items():
        for src in B.SOURCES:
            rows = []
            for st in steps:
                m = st["metrics"]
                rows.append({"set_slope": st["set_slope"],
                             "slope_err_sys_mL_per_mmHg": m["slope_sys"]["alone"][src]["mean"],
                             "slope_err_sys_ci95": m["slope_sys"]["alone"][src]["ci95"],
                             "slope_err_dia_mL_per_mmHg": m["slope_dia"]["alone"][src]["mean"],
                             "slope_err_dia_ci95": m["slope_dia"]["alone"][src]["ci95"],
                             "vol_rms_mL": m["vol_rms_mL"]["alone"][src]["mean"],
                             "removal_slope_sys": m["slope_sys"]["removal"][src]["mean"],
                             "removal_slope_dia": m["slope_dia"]["removal"][src]["mean"],
                             "resolvable": bool(m["slope_sys"]["alone"][src]["resolvable"]
                                                or m["slope_dia"]["alone"][src]["resolvable"])})
            per_source.setdefault(src, {})[op] = rows
        total[op] = [{"set_slope": st["set_slope"], **{f"{m}": st["metrics"][m]["total"] for m in B.METRICS},
                      "float_err_sys": st["metrics"]["slope_sys"].get("float_err"),
                      "fixed_err_sys": st["metrics"]["slope_sys"].get("fixed_err"),
                      "float_err_dia": st["metrics"]["slope_dia"].get("float_err"),
                      "fixed_err_dia": st["metrics"]["slope_dia"].get("fixed_err")} for st in steps]
        inter[op] = [{"set_slope": st["set_slope"], "slope_sys": st["metrics"]["slope_sys"].get("interaction"),
                      "slope_dia": st["metrics"]["slope_dia"].get("interaction")} for st in steps]
    out["per_source"] = per_source
    out["total"] = total
    out["interaction"] = inter
    out["pv"] = {r["variant"]: r["pv"] for r in budget_res if "pv" in r}
    # analytic vs Monte Carlo
    pred = A.white_prediction(inj_res, budget_res)
    rows, ratios = [], []
    for src, by_step in pred.get(stair.name, {}).items():
        for si, d in by_step.items():
            for m in ("slope_sys", "slope_dia"):
                mc = A.mc_rms(budget_res, stair.name, src, si, m)
                an = d[f"{m}_rms"]
                ratio = mc / an if an and an > 0 and np.isfinite(mc) else float("nan")
                rows.append({"source": src, "set_slope": stair.slopes[si], "metric": m, "analytic_rms": an,
                             "mc_rms": mc, "ratio_mc_over_analytic": ratio})
                if np.isfinite(ratio) and ratio > 0:
                    ratios.append(ratio)
            rows.append({"source": src, "set_slope": stair.slopes[si], "metric": "vol_rms_mL",
                         "analytic_rms": d["vol_rms_mL"],
                         "mc_rms": _vol_alone(contrib, stair.name, si, src), "ratio_mc_over_analytic": None})
    lr = np.log(np.array(ratios)) if ratios else np.zeros(0)
    out["analytic"] = {"gain_g": A.GAIN, "lsb": {k: {"point": a, "q": b} for k, (a, b) in A.lsb().items()},
                       "rows": rows,
                       "agreement_factor_geomean": float(np.exp(np.mean(np.abs(lr)))) if lr.size else None,
                       "agreement_factor_p90": float(np.exp(np.quantile(np.abs(lr), 0.9))) if lr.size else None,
                       "agreement_factor_max": float(np.exp(np.max(np.abs(lr)))) if lr.size else None}
    biases = [A.table_bias(stair, s) for s in seeds[:2]]
    out["biases"] = {"tables": biases, "gain_rounding_rel": A.gain_rounding(),
                     "slope_fmt": {str(s): A.slope_format_bias(s) for s in stair.slopes},
                     "limit_cycle_bound": A.limit_cycle_bound()}
    out["limit_cycles"] = lc_res
    # map: bit-exact minus float slope error per grid point (mean over seeds)
    by = B._by(map_res)
    mp = []
    for op in grid:
        vs = by[op.name]
        d_sys = [vs["fixed"][s]["steps"][0]["slope_sys"] - vs["float"][s]["steps"][0]["slope_sys"] for s in map_seeds]
        d_dia = [vs["fixed"][s]["steps"][0]["slope_dia"] - vs["float"][s]["steps"][0]["slope_dia"] for s in map_seeds]
        d_vol = [B._sq(vs["fixed"][s]["steps"][0]["vol_rms_mL"], vs["float"][s]["steps"][0]["vol_rms_mL"]) for s in map_seeds]
        mp.append({"slope": op.slopes[0], "intercept_mL": op.intercept_mL, "rate_bpm": op.rate_bpm,
                   "stroke_mL": op.stroke_mL, "d_slope_sys": float(np.nanmean(d_sys)),
                   "d_slope_dia": float(np.nanmean(d_dia)), "d_vol_rms_mL": float(np.nanmean(d_vol)),
                   "float_slope_sys": float(np.nanmean([vs["float"][s]["steps"][0]["slope_sys"] for s in map_seeds]))})
        # CHOICE: a point where the float controller itself misses the set slope by > 10 % (the set
        # point clamped at 50/300 mL over part of the beat) is outside the operating region: kept in
        # the map, flagged, and left out of the summary.
        mp[-1]["in_region"] = bool(abs(mp[-1]["float_slope_sys"] / op.slopes[0] - 1.0) < 0.10)
    out["map"] = mp
    inr = [m for m in mp if m["in_region"]]
    out["map_summary"] = {
        "points": len(mp), "in_region": len(inr),
        **{f"{k}_{stat}": (float(fn(np.array([m[k] for m in inr]))) if inr else None)
           for k in ("d_slope_sys", "d_slope_dia") for stat, fn in
           (("mean", np.mean), ("rms", lambda a: np.sqrt(np.mean(a ** 2))), ("max_abs", lambda a: np.max(np.abs(a))))}}
    # trade: each alternative's total against float (same seeds)
    fl = {r["seed"]: r for r in budget_res if r["variant"] == "float"}
    tr = []
    for var, cost in trade:
        rs = [r for r in trade_res if r["variant"] == var.name]
        e_sys = [np.mean([abs(a["slope_sys"] - b["slope_sys"]) for a, b in zip(r["steps"], fl[r["seed"]]["steps"])]) for r in rs]
        e_dia = [np.mean([abs(a["slope_dia"] - b["slope_dia"]) for a, b in zip(r["steps"], fl[r["seed"]]["steps"])]) for r in rs]
        d_sys = [np.mean([a["slope_sys"] - b["slope_sys"] for a, b in zip(r["steps"], fl[r["seed"]]["steps"])]) for r in rs]
        d_vol = [np.mean([B._sq(a["vol_rms_mL"], b["vol_rms_mL"]) for a, b in zip(r["steps"], fl[r["seed"]]["steps"])]) for r in rs]
        tr.append({"alternative": var.name.split(":", 1)[1], "model": var.kind, **cost,
                   "mean_abs_d_slope_sys": float(np.mean(e_sys)), "mean_abs_d_slope_dia": float(np.mean(e_dia)),
                   "d_slope_sys": B.mean_ci(d_sys), "d_vol_rms_mL": float(np.mean(d_vol))})
    out["trade"] = tr
    # nonlinear curves: the set-point table as a source
    nl = {}
    for op in nl_ops:
        rs = [r for r in nl_res if r["op"] == op.name]
        f = {r["seed"]: r for r in rs if r["variant"] == "float"}
        rows = []
        for v in nl_vars[1:]:
            sub = [r for r in rs if r["variant"] == v.name]
            rows.append({"variant": v.name,
                         "d_slope_sys": B.mean_ci(r["steps"][0]["slope_sys"] - f[r["seed"]]["steps"][0]["slope_sys"] for r in sub),
                         "d_slope_dia": B.mean_ci(r["steps"][0]["slope_dia"] - f[r["seed"]]["steps"][0]["slope_dia"] for r in sub),
                         "vol_rms_mL": float(np.mean([r["steps"][0]["vol_rms_mL"] for r in sub])),
                         "float_vol_rms_mL": float(np.mean([f[r["seed"]]["steps"][0]["vol_rms_mL"] for r in sub]))})
        nl[op.name] = {"float_slope_sys": float(np.mean([r["steps"][0]["slope_sys"] for r in f.values()])),
                       "float_slope_dia": float(np.mean([r["steps"][0]["slope_dia"] for r in f.values()])),
                       "rows": rows}
    out["nonlinear"] = nl
    return out


def _vol_alone(contrib: dict, op: str, si: int, src: str):
    return contrib[op][si]["metrics"]["vol_rms_mL"]["alone"][src]["mean"]
