"""The chamber family benchmark's cases, synthesised and diagnosed in worker processes.

One case = ``verify.synth.synthesize(effect, seed, duration)`` then the chamber
diagnosis of that recording (the diagnosis never sees the truth; the worker returns
both for scoring). Cases are independent, so they run on ``workers`` processes
(default: the machine's cores; each process fits on one thread, so two cases use
two cores). Results come back in case order whatever order the workers finish in.

Never: score a case (the benchmark does), or share anything between cases but the
numba cache on disk.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Sequence


def diagnose_case(effect: str, seed: int, duration_s: float) -> dict:
    """Synthesise one recording and diagnose it: the diagnosis's summary and the truth."""
    from verify.synth import synthesize

    return diagnose_synth(synthesize(effect, seed, duration_s), effect, seed)


def diagnose_synth(syn, effect: str, seed: int) -> dict:
    """The chamber diagnosis of one synthesised recording (``verify.synth.Synth``): its summary, the truth, and
    for scoring what the diagnosis's calibration leaves of the effect without noise (``chamber_visible``) and
    what a replay of each beat from its true start leaves (``verify.synth_beat_replay``, in the truth)."""
    from ref.recording import Recording
    from verify.benchmarks.chamber_visible import visible_footprint
    from verify.diagnose.engine import diagnose
    from verify.diagnose.nominal.chamber import Chamber

    d = diagnose(Recording(syn.recording, syn.sidecar, f"synth-{effect}-{seed}"), Chamber())
    keep = ("key", "heldout_improvement_pct", "heldout_improvement_raw_pct", "heldout_improvement_raw_se_pct",
            "heldout_improvement_unprofiled_pct",
            "delta_aic", "delta_bic", "significant", "aliases", "parameters", "side_evidence", "raw_test_waived",
            "named_on_heldout_alone", "named_on_raw_evidence", "vetoed_by_raw_test", "nominal_shift")
    ranking = [{k: r[k] for k in keep if k in r} for r in d.ranking if r.get("applicable", True)]
    truth = syn.truth
    if effect != "none" and "footprint_beat_replay_rel_noise" not in truth:
        from verify.synth_beat_replay import beat_footprint

        truth = dict(truth, footprint_beat_replay_rel_noise=beat_footprint(truth)["footprint"])
    return {"effect": effect, "seed": seed, "named": d.effect, "effects": list(d.effects),
            "parameters": d.parameters, "truth": truth, "timing_s": d.timing_s, "ranking": ranking,
            "unexplained": sorted((d.unexplained or {}).keys()), "visible": visible_footprint(syn)}


def worker_init() -> None:
    """A case worker's set-up (also ``verify.benchmarks.chamber_synth_experiment``'s)."""
    import verify.diagnose.engine as engine

    engine.FIT_THREADS = 1  # one core per case: the pool is the parallelism


def run_cases(cases: Sequence[tuple[str, int]], duration_s: float, workers: int | None = None,
              progress: Callable[[dict], None] | None = None) -> list[dict]:
    """``diagnose_case`` for every (effect, seed), on ``workers`` processes; results in case order."""
    n = max(1, min(len(cases), workers or (os.cpu_count() or 1)))
    if n == 1:
        out = []
        for eff, seed in cases:
            out.append(diagnose_case(eff, seed, duration_s))
            if progress:
                progress(out[-1])
        return out
    with ProcessPoolExecutor(max_workers=n, initializer=worker_init) as pool:
        futs = [pool.submit(diagnose_case, eff, seed, duration_s) for eff, seed in cases]
        out = []
        for f in futs:
            out.append(f.result())
            if progress:
                progress(out[-1])
        return out
