"""The faithful per-beat footprint of a planted effect: what a prediction of each beat from its start leaves.

The diagnosis predicts each beat from its measured start state on the logged valve command and
pump flow, after calibrating the bench's *(estimate)* parameters. So what it can see of an effect
is neither the closed-loop imprint (the controller masks it, and a replay on the command unmasks
it) nor the closed-loop footprint (a slow drift of the state is gone once each beat restarts from
its measured state). This module measures it with the synth's own machinery, never the
diagnosis's: the noiseless closed loop with the effect is run once with its plant state kept at
every beat start (``run_closed_loop(capture_ticks=...)``); the nominal plant (no effect) is then
replayed beat by beat from those states on that run's own command, tick by tick, through the
synth's integrator (``ref.plant.advance_tick``, RK4 x ``SYNTH_N_SUB``); the seven PERTURB factors
are refitted (to 1 +- 2u, the chord method of ``verify.synth.Refit``) so the replay matches the
run's p_fluid, p_air and w relative to their noise; the footprint is the largest rms per channel
of what is left, over the complete beats.

CHOICE: the start state is the plant's true one (w, P_a and the spool), where the diagnosis has
the measured one: a reading off by a gain or a lag starts the replay where the plant is, and its
own error shows as residual, as it would in a diagnosis started from the truth. The captured
run is the synth's run to rounding (about 1e-11: the integrator's scratch starts afresh at each
capture), so the footprint of a record is reproducible but not the recording itself: the
recording always comes from the uncaptured run.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numba import njit

from ref.bench_params import Bench
from ref.plant import N_LOG, N_WORK, NX, X_PA_Pa, X_SPOOL_mV, X_W_mm, advance_tick
from ref.plant_params import N_AUG, pack_plant

L_CHANNELS = (1, 2, 3)  # ref.plant's L_P_FLUID_mmHg, L_P_AIR_mmHg, L_W_mm: the measured channels


@njit(cache=True)
def _replay_beats(prm: np.ndarray, aug: np.ndarray, x_starts: np.ndarray, k_starts: np.ndarray,
                  k_ends: np.ndarray, u_ticks: np.ndarray, t0_s: float, tick_s: float, n_sub: int,
                  log_t: np.ndarray, log_first: np.ndarray, log_out: np.ndarray) -> None:
    """Each beat ``b`` integrated from ``x_starts[b]`` over ticks ``k_starts[b]..k_ends[b]-1`` (recorded ticks,
    tick ``k`` at ``t0_s + k tick_s``) on the command ``u_ticks``; its logger rows from ``log_first[b]``."""
    for b in range(x_starts.shape[0]):
        x = x_starts[b].copy()
        work = np.zeros((N_WORK, NX))
        brk = np.zeros(64)
        log_pos = np.zeros(1, dtype=np.int64)
        log_pos[0] = log_first[b]
        for k in range(k_starts[b], k_ends[b]):
            advance_tick(t0_s + k * tick_s, tick_s, n_sub, x, u_ticks[k], prm, aug, work, brk, log_t, log_pos,
                         log_out)


class BeatReplay:
    """What a refit of the (estimate) factors leaves of one noiseless effect run, beat by beat.

    ``bench``: the nominal bench; ``true_bench``: the record's perturbed one (its noise is kept);
    ``op``, ``f``: the operating point and the true factors; ``aug``: the planted effect's slots.
    """

    def __init__(self, bench: Bench, true_bench: Bench, op: dict, f: dict, duration_s: float, seed: int,
                 aug: np.ndarray) -> None:
        from ref.closed_loop import T_U_mV
        from verify import synth

        self.bench, self.noise, self.op, self.n_sub = bench, true_bench.noise, op, synth.SYNTH_N_SUB
        self.keys = list(synth.PERTURB)
        self.f0 = np.array([f[k] for k in self.keys])
        self.bounds = synth.refit_bounds()
        scale = synth._noise_rms(bench)
        self.scale = np.array([scale[ch] for ch in synth.NOISE_CHANNELS])
        probe = synth._run(true_bench, op, duration_s, seed, np.zeros(N_AUG), noise=False)
        tick_s = true_bench.controller.ts_s
        t_rel = probe.log_t - probe.t_start_s
        starts = synth.beat_starts(probe.logger["q_in_Lmin"].to_numpy())  # the pump is the same in every run
        ticks = np.floor(t_rel[starts] / tick_s + 1e-9).astype(np.int64)
        self.k_starts, self.k_ends = ticks[:-1], ticks[1:]
        if self.k_starts.size == 0:
            raise ValueError("no complete beat to replay")
        run = synth._run(true_bench, op, duration_s, seed, aug, noise=False,
                         capture_ticks=[int(k) for k in self.k_starts])
        self.log_t, self.t0_s, self.tick_s = run.log_t, run.t_start_s, tick_s
        self.u_ticks = np.ascontiguousarray(run.tick_out[:, T_U_mV])
        self.x_starts = np.zeros((self.k_starts.size, NX))
        for j in (X_W_mm, X_PA_Pa, X_SPOOL_mV):
            self.x_starts[:, j] = run.captured[:, j]
        self.log_first = np.searchsorted(self.log_t, self.t0_s + self.k_starts * tick_s - 1e-12).astype(np.int64)
        last = int(np.searchsorted(self.log_t, self.t0_s + self.k_ends[-1] * tick_s - 1e-12))
        self.rows = np.arange(int(self.log_first[0]), last)[::synth.FOOTPRINT_STEP]
        self.target = self._stack(run.log_out)

    def _stack(self, log_out: np.ndarray) -> np.ndarray:
        return np.concatenate([log_out[self.rows, c] / s for c, s in zip(L_CHANNELS, self.scale)])

    def model(self, x: np.ndarray) -> np.ndarray:
        """The measured channels of the nominal plant at the factors ``x``, replayed beat by beat."""
        from verify import synth

        b = replace(synth.bench_with_factors(self.bench, self.op, dict(zip(self.keys, map(float, x)))),
                    noise=self.noise)
        out = np.zeros((self.log_t.size, N_LOG))
        _replay_beats(pack_plant(b), np.zeros(N_AUG), self.x_starts, self.k_starts, self.k_ends, self.u_ticks,
                      self.t0_s, self.tick_s, self.n_sub, self.log_t, self.log_first, out)
        return self._stack(out)

    def footprint(self) -> dict:
        """The refit's residual: rms per measured channel over the beats relative to noise, the largest
        (``footprint``), the same at the true factors before any refit (``imprint``), and the refit factors."""
        from scipy.optimize import least_squares

        from verify import synth

        jac = synth.chord_jacobian(self.model, self.f0)
        r0 = self.model(self.f0) - self.target
        sol = least_squares(lambda x: self.model(x) - self.target, self.f0, jac=lambda x: jac, bounds=self.bounds,
                            x_scale=0.05, max_nfev=synth.FOOTPRINT_NFEV)
        m = len(L_CHANNELS)
        left, before = sol.fun.reshape(m, -1), r0.reshape(m, -1)
        rms = {ch: float(np.sqrt(np.mean(left[i] ** 2))) for i, ch in enumerate(synth.NOISE_CHANNELS)}
        return {"footprint": max(rms.values()), "by_channel": rms,
                "imprint": float(max(np.sqrt(np.mean(before[i] ** 2)) for i in range(m))),
                "factors": dict(zip(self.keys, map(float, sol.x)))}


def beat_footprint(truth: dict, bench: Bench | None = None) -> dict:
    """The faithful per-beat footprint of a ``synthesize`` truth's planted effect (``BeatReplay.footprint``)."""
    from ref.bench_params import BENCH
    from verify import synth

    bench = BENCH if bench is None else bench
    op = truth["operating"]
    f = truth["perturbed"]["factors"]
    true_bench = synth._true_bench_of(bench, op, f, truth.get("logger_input_noise", True))
    aug = np.zeros(N_AUG)
    if truth["effect"] != "none":
        aug[int(truth["slot"])] = synth.slot_value(truth)
    return BeatReplay(bench, true_bench, op, f, float(truth["duration_s"]), int(truth["seed"]), aug).footprint()


def _row_with_beat_footprint(log: str, i: int, row: dict) -> dict:
    from ref.errors import KitError
    from verify import synth
    from verify.benchmarks.chamber_synth_experiment import same_recording

    if row["effect"] == "none":
        return row
    t = synth.synthesize(row["effect"], int(row["seed"]), float(row["duration_s"])).truth
    if not same_recording(t, row):
        raise KitError(f"the synth no longer gives {row['effect']} {row['seed']}'s recording", file=log, row=i + 1,
                       field="truth_parameters", value=t["parameters"])
    return dict(row, footprint_beat_replay_rel_noise=beat_footprint(t)["footprint"])


def add_beat_footprints(log: str, out: str, workers: int = 1) -> list[dict]:
    """Every row of a chamber benchmark log with its recording's faithful per-beat footprint added (effect
    rows), written to ``out`` atomically in the log's order. Each recording is synthesised again and must be the
    row's (``chamber_synth_experiment.same_recording``): nothing is diagnosed again."""
    import json
    from concurrent.futures import ProcessPoolExecutor

    from ref.atomic import write_text
    from verify.benchmarks.diagnose_chamber import read_log

    rows = read_log(log)
    with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
        done = list(pool.map(_row_with_beat_footprint, [str(log)] * len(rows), range(len(rows)), rows))
    write_text(out, "".join(json.dumps(r) + "\n" for r in done))
    return done


if __name__ == "__main__":
    import argparse
    import sys

    from ref.errors import KitError

    ap = argparse.ArgumentParser(description="add each effect case's faithful per-beat footprint to a chamber "
                                             "benchmark log")
    ap.add_argument("log")
    ap.add_argument("out")
    ap.add_argument("--workers", type=int, default=1)
    a = ap.parse_args()
    try:
        add_beat_footprints(a.log, a.out, a.workers)
    except (KitError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)  # bad input, as the compliance CLI exits
