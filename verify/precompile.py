"""Compile the kit's numba kernels once, in parallel processes, before a run that needs most of them.

numba compiles a kernel the first time it is called with a new type signature and caches it beside its
source (``cache=True``). A fresh clone has no cache, and ``pytest -n 2`` then has both workers compile the
same kernels at the same time: measured on the 2-core machine (session 14), the suite takes 14 min on a
fresh clone and 6.3 min with a warm cache; after this module (3.6 min on a fresh clone) it takes 7.5 min.
Each task here runs one part of the kit on a tiny input, so the kernels it reaches are compiled and cached,
and the tasks share the cores. With a warm cache this takes about 20 s. ``make test`` and ``make demo`` run
it first (``python -m verify.precompile``).

Never: use a task's result (each exists only for the cache), or hold a check: a kernel it misses is
compiled where it is first called, as before. A task that fails is named and the exit status is 1; the
Makefile goes on to the tests or the report, which then compile what it left.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]


def _closed_loop_and_synth() -> None:
    """The float controller's closed loop, the logger and noise, the synth's sizing and refit."""
    from verify.synth import synthesize

    synthesize("air_leak", 0, 5.0)


def _budget_controllers() -> None:
    """The budget's controllers in the loop: the float one, the integer model's plug and the hybrid one."""
    from verify import budget as B

    op = B.OperatingPoint("precompile", slopes=(0.8,), beats_per_step=2)
    for var in B.budget_variants()[:3]:  # float, fixed (kind "int"), fixed-<first source> (kind "hybrid")
        B.run_variant(op, var, 0)


def _model_in_the_loop() -> None:
    """The integer model as the loop's controller."""
    from ref.closed_loop import run_closed_loop
    from verify.model_runtime import model_plug

    run_closed_loop(0.5, controller=model_plug()).recording()


def _integer_model() -> None:
    """The integer model of the datapath and the float engine on a golden stimulus."""
    from golden.stimulus import read_stimulus
    from verify.engines import run_float
    from verify.model_runtime import run_model_raw

    stim = read_stimulus(ROOT / "golden" / "vectors" / "edge_adc.stim")
    run_model_raw(stim)
    run_float(stim)


def _chamber_diagnosis() -> None:
    """The chamber nominal's replay and a measurement-side family (sensor_lag's lag windows), on the bundled
    example recording (not a synthesised one: the closed loop is the other lane's)."""
    from ref.recording import read_recording
    from verify.diagnose.base import augmentation_classes
    from verify.diagnose.engine import Engine
    from verify.diagnose.nominal.chamber import Chamber

    nom = Chamber()
    data = nom.prepare(read_recording(ROOT / "data" / "chamber-example" / "recording.parquet"))
    fams = [c for c in augmentation_classes() if c.name in ("sensor_lag", "fluid_inertance")
            and "plant_aug" in c.hooks]
    Engine(nom, data, families=fams).run()


def _model_bounds() -> None:
    """The integer model's and the float datapath's sweeps over every code (the model's float bounds)."""
    from verify.model_bound_check import bound_table

    bound_table(quick=True)


def _nonlinear_experiment() -> None:
    """The nonlinear-curve experiment's loader, on the C firmware (built by ``verify.c_ffi``) and the float
    controller."""
    from verify.commands.curve import run

    run(quick=True)


def _lumped_diagnosis() -> None:
    """The two-element Windkessel nominal and the lumped synth."""
    from verify.diagnose.engine import diagnose
    from verify.diagnose.nominal.windkessel import Windkessel2
    from verify.diagnose.synth_lumped import make_recording

    rec, _ = make_recording(None, 0, duration_s=20.0)
    diagnose(rec, Windkessel2())


# CHOICE: two lanes, one process each, about equal on the 2-core machine (cold, session 14: the closed loop
# 156 s and the budget's controllers 15 s more, the integer model 76 s, the chamber nominal 54 s, the model
# bounds 50 s: lanes of 198 s and 213 s). A lane's later tasks reuse its earlier ones' kernels; the lanes
# share as few kernels as possible, since two processes compiling the same kernel at once is the waste this
# module is here to avoid.
LANES: tuple[tuple[Callable[[], None], ...], ...] = (
    (_closed_loop_and_synth, _budget_controllers, _model_in_the_loop),
    (_integer_model, _chamber_diagnosis, _lumped_diagnosis, _model_bounds, _nonlinear_experiment),
)


def _run_lane(lane: int) -> list[tuple[str, float, str]]:
    """Each task of the lane: its name, seconds, and its error ("" if none). A task that fails does not stop
    the lane: its kernels are then compiled where they are first called."""
    out = []
    for task in LANES[lane]:
        t0 = time.perf_counter()
        try:
            task()
            err = ""
        except Exception as e:  # noqa: BLE001 - reported and counted in the exit status, never hidden
            err = f"{type(e).__name__}: {e}"
        out.append((task.__name__.lstrip("_"), time.perf_counter() - t0, err))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m verify.precompile", description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=min(len(LANES), os.cpu_count() or 1),
                    help=f"parallel processes, at most {len(LANES)} (default: one per core)")
    args = ap.parse_args(argv)
    if not 1 <= args.jobs <= len(LANES):
        print(f"precompile: --jobs must be 1-{len(LANES)}, got {args.jobs}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    failed = 0
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for lane in pool.map(_run_lane, range(len(LANES))):
            for name, s, err in lane:
                if err:
                    failed += 1
                    print(f"precompile: {name} failed after {s:.1f} s ({err}); its kernels compile where first "
                          "called", file=sys.stderr)
                else:
                    print(f"precompile: {name} {s:.1f} s")
    print(f"precompile: done in {time.perf_counter() - t0:.1f} s" + (f", {failed} task(s) failed" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
