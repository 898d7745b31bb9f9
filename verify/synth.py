"""Synthetic bench recordings with ONE concealed effect of effects.md (or none), for proving the diagnosis.

Holds: ``FAMILIES`` (the effect families the plant implements, each mapped to
its ``ref.plant_params`` augmentation slot), ``synthesize(effect, seed, ...)``
and ``write_synth(...)``: random plausible operating conditions (set-point
slope/intercept with one or two set-point changes, pump rate/stroke/systole,
orifice setting), the bench's *(estimate)* parameters perturbed within their
uncertainty, the closed loop (float controller, sensor noise, 512 Hz logger,
DAQ) run by ``ref.closed_loop`` with ``n_sub = 4`` RK4 steps per tick (the
diagnosis replays with Heun steps at the logger's samples: no shared step or
scheme), and the effect sized so its imprint is below the sensor noise.

Concealment (measured, not assumed): the effect's *imprint* is the difference
between two noiseless runs of the same closed loop with and without it. The
slot value is scaled (the imprint is close to linear in it) until the largest
imprint rms over the measured channels p_fluid, p_air, w is ``size_rel_noise``
(0.3-0.7, seeded) times that channel's sensor noise rms: the effect is below
the noise of the raw residual, and the loop masks what it regulates (volume).
Where the operating point cannot carry the effect at that size (at the top of
its plausible range the imprint stays off it by more than a factor 2) the
operating point is redrawn (``REDRAW_FACTOR``, ``MAX_REDRAWS``). An effect
the (estimate) parameters can mimic is enlarged until a refit of them leaves
half its drawn size (``Refit``, ``_floor``): concealed by the calibration.

The truth (effect, parameters, imprint) goes to ``truth.json`` BESIDE the
recording, never into the recording or its sidecar. Never: import or call the
diagnosis (``verify.diagnose``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from ref.bench_params import BENCH, M_PER_IN, ML_PER_M3, PA_PER_MMHG, Bench
from ref.errors import KitError
from ref.host_commands import CMD_SET_LINEAR
from ref.plant_params import (A_AIR_LEAK_C, A_ELASTIC_K3_Pa_per_mm3, A_EXHAUST_C_REL, A_GAIN_REL_AIR,
                              A_GAIN_REL_DEFL, A_GAIN_REL_FLUID, A_GAS_N_MINUS_1, A_INERTANCE_Pa_s2_per_m3,
                              A_LAG_TAU_AIR_s, A_LAG_TAU_DEFL_s, A_LAG_TAU_FLUID_s, A_ORIF_LAMINAR_Pa_s_per_m3,
                              A_PNEU_DELAY_s, A_SERIES_R_Pa_s_per_m3, A_SKEW_AIR_s, A_SKEW_DEFL_s, A_SKEW_FLUID_s,
                              A_SUPPLY_DROOP_REL, A_TRAPPED_AIR_m3, A_VALVE_BACKLASH_mV, A_VISCO_Pa_s_per_m3,
                              N_AUG)

SYNTH_N_SUB = 4  # CHOICE: 4 RK4 steps per 2 ms tick (the diagnosis: one Heun step per 1.95 ms log sample)
SETTLE_S = 5.0
CONCEAL_RANGE = (0.3, 0.7)  # imprint rms / sensor noise rms, drawn per recording
# CHOICE: an operating point where the effect cannot be sized within a factor 2 of its drawn size inside its
# plausible range is redrawn (own seeded stream, at most MAX_REDRAWS times): e.g. supply_droop, whose imprint
# scales with the supply opening, left 0.005 x noise at 0.6 on a record whose valve barely opens to supply
# (a record that tests nothing), and 1.3 x noise at 0.005 on another operating point (not concealed).
# The truth says how many redraws it took (``operating_redraws``).
REDRAW_FACTOR = 2.0
MAX_REDRAWS = 8
NOISE_CHANNELS = ("p_fluid_mmHg", "p_air_mmHg", "w_mm")
# CHOICE (session 6): an effect the (estimate) parameters can mimic is gone after any calibration (a laminar
# orifice part is another orifice area at one mean flow; session 5 measured orifice_law keeping 3-5 % of its
# imprint, verify.synth_footprint). The same factor as the redraw: an effect whose *footprint* (what a refit
# of the seven PERTURB factors leaves, ``Refit``) is below target / REDRAW_FACTOR is
# enlarged until its footprint is target / REDRAW_FACTOR. Its imprint is then above the drawn size, but the
# residual an engineer sees after calibrating is still below the noise: concealed by the calibration.
# A record whose footprint already carries it is sized as before, bit for bit.
# The per-beat footprint (session 12): the same refit's residual with a quadratic per beat and channel taken out
# (``per_beat_rms``), recorded beside the closed-loop one (``footprint_beat_rel_noise_refit``). The diagnosis
# predicts each beat from its measured start state, so a slow drift of the state is gone before any family is
# tried: the orifice_law records, enlarged to a closed-loop footprint of 0.18-0.35 x noise, keep 0.006-0.025 x
# noise per beat. CHOICE: it is an analysis figure, and the benchmark is not sized by it. As a floor
# (``synthesize(..., per_beat_floor=True)``: an effect whose per-beat footprint is below 0.9 x target /
# REDRAW_FACTOR, the floor's own tolerance, enlarged until it is target / REDRAW_FACTOR) it named all five
# orifice_law records, but the quadratic also takes out what the diagnosis does see: the smooth within-beat
# shape of an instantaneous effect (R_s*Q_in, k3*w^3) or of a reading off by a gain, so it enlarged those
# 1.2-7 x past the concealment the imprint sizing gives them (docs/synth.md).
# The faithful per-beat measure (session 18, verify.synth_beat_replay): the nominal plant replayed beat by beat
# from the true state at each beat start on the run's own command, through this module's integrator, the
# (estimate) factors refitted. It keeps what a restart does not remove (R_s*Q_in, a gain); only a restart's
# level and drift go. On the committed benchmark's records the orifice_law ones leave 0.02-0.06 x noise, every
# other record 0.09 or more. CHOICE: an experiment, not the benchmark's sizing (``beat_floor=True``: the floor
# held for it too). It names 3 of the benchmark's 5 orifice_law records, but an orifice part large enough for
# a per-beat prediction to see leaves 0.83-2.29 x noise after a closed-loop recalibration (7 of 8 records above
# it): no size of a laminar part is both seen beat by beat and concealed in a closed-loop replay of the
# calibrated bench (docs/synth.md).
FOOTPRINT_CHANNELS = NOISE_CHANNELS + ("u_valve_mV",)  # u: the diagnosis's input, so it is evidence too
FOOTPRINT_STEP = 4  # every 4th logger sample (128 Hz): the refit directions are slower than 30 Hz
FOOTPRINT_DF = 1e-4  # factor step of the refit's central-difference Jacobian
FOOTPRINT_NFEV = 20  # closed-loop runs of the refit's trust-region steps at most


@dataclass(frozen=True)
class Family:
    """One plant-implemented family: its slot, the parameter name the diagnosis reports, sizing bounds."""

    name: str
    slot: int
    param: str       # name of the parameter in the chamber augmentation (same unit as the slot)
    trial: float     # slot value of the sizing run
    lo: float        # plausible magnitude range of the slot value
    hi: float
    signed: bool
    how: str         # how it is concealed (docs/synth.md repeats it)


FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("membrane_nonlinear_elasticity", A_ELASTIC_K3_Pa_per_mm3, "k3_Pa_per_mm3", 0.01, 1e-4, 0.2, False,
           "an elastic pressure k3*w^3 below the pressure noise at the recording's deflections; the "
           "controller keeps V on the set point, so it only shows in P_f - P_a"),
    Family("gas_polytropic", A_GAS_N_MINUS_1, "n_minus_1", 0.02, 1e-3, 0.3, False,
           "a polytropic index 1 + n' changing the air swings by a fraction of the noise; the loop's "
           "valve command absorbs most of the stiffer air"),
    Family("air_leak", A_AIR_LEAK_C, "leak_C_m3_per_s_Pa", 2e-11, 1e-13, 2e-9, False,
           "a leak to atmosphere the integrator compensates by a small bias of the valve command toward supply; "
           "the pressures stay on their set point"),
    Family("valve_asymmetry", A_EXHAUST_C_REL, "exhaust_rel", 0.1, 0.01, 0.6, True,
           "an exhaust conductance off by a fraction; the proportional loop compensates it within the tick"),
    Family("orifice_law", A_ORIF_LAMINAR_Pa_s_per_m3, "R_lin_Pa_s_per_m3", 1e7, 1e5, 3e8, False,
           "a laminar part of the peripheral resistance; the orifice area (an estimate) absorbs most of it"),
    Family("series_resistance", A_SERIES_R_Pa_s_per_m3, "R_s_Pa_s_per_m3", 2e5, 1e3, 1e7, False,
           "a pressure drop R_s*Q_in in front of the fluid tap, below the pressure noise at peak inflow"),
    Family("supply_droop", A_SUPPLY_DROOP_REL, "droop_rel", 0.1, 0.005, 0.6, False,
           "the supply sagging with the opening; the controller opens the valve a little further"),
    Family("sensor_gain_offset", -1, "gain", 0.01, 1e-3, 0.15, True,
           "a gain error of one transducer, its imprint below that channel's noise; on the fluid channel the "
           "controller follows the wrong reading, so V(P) still looks right"),
    Family("membrane_viscoelasticity", A_VISCO_Pa_s_per_m3, "R_v_Pa_s_per_m3", 2e5, 1e3, 1e8, False,
           "a latex damping pressure R_v*dVm/dt in P_f - P_a, below the pressure noise at peak membrane flow; the "
           "controller keeps V on the set point, and the small PV-loop opening is not visible by eye"),
    Family("fluid_inertance", A_INERTANCE_Pa_s2_per_m3, "L_Pa_s2_per_m3", 3e6, 1e5, 1e8, False,
           "an outlet-line inertance L (L dQ_out/dt = P_f - P_res - dP_orifice) whose ringing of P_f at the "
           "systole edges stays below the pressure noise; the orifice damps it within a beat and the loop "
           "regulates the volume it shifts"),
    Family("trapped_air", A_TRAPPED_AIR_m3, "V_b0_m3", 5e-6, 1e-8, 5e-5, False,
           "a bubble (volume V_b0 at atmospheric pressure) adding isothermal compliance to the hydraulic side; "
           "its smoothing of P_f and deflection is below the noise, and the controller, which regulates the "
           "membrane volume, does not see the fluid it stores"),
    Family("pneumatic_line", A_PNEU_DELAY_s, "delay_s", 3e-3, 1e-4, 0.03, False,
           "a transport delay of the valve's action on the chamber; the air pressure lags the command by a "
           "few ms, a shift far below the noise of the raw residual, and the loop's integrator hides the "
           "phase it costs"),
    Family("valve_hysteresis", A_VALVE_BACKLASH_mV, "backlash_mV", 20.0, 0.5, 300.0, False,
           "a spool backlash of b mV: at each command reversal the air pressure stays flat until the command "
           "has moved b; the controller pushes through the play within a few ticks, so the flat spots are "
           "below the air-pressure noise"),
    Family("sensor_lag", -2, "tau_s", 2e-3, 2e-4, 0.05, False,
           "a first-order low-pass on one transducer (controller ADC and logger alike), its delay of that "
           "channel below the noise; on the fluid or deflection channel the controller follows the lagged "
           "reading"),
    Family("channel_skew", -3, "skew_s", 5e-4, 1e-5, 5e-3, True,
           "one logged channel sampled s late (or early) relative to the logger instant: a residual "
           "s*dx/dt below that channel's noise; the controller's ADC is not affected, so the loop is unchanged"),
)}
GAIN_SLOTS = {"p_fluid_mmHg": A_GAIN_REL_FLUID, "p_air_mmHg": A_GAIN_REL_AIR, "w_mm": A_GAIN_REL_DEFL}
LAG_SLOTS = {"p_fluid_mmHg": A_LAG_TAU_FLUID_s, "p_air_mmHg": A_LAG_TAU_AIR_s, "w_mm": A_LAG_TAU_DEFL_s}
SKEW_SLOTS = {"p_fluid_mmHg": A_SKEW_FLUID_s, "p_air_mmHg": A_SKEW_AIR_s, "w_mm": A_SKEW_DEFL_s}
# Families with a channel choice: the slot per channel (the channel is drawn per recording).
CHANNEL_SLOTS = {"sensor_gain_offset": GAIN_SLOTS, "sensor_lag": LAG_SLOTS, "channel_skew": SKEW_SLOTS}
# Families of effects.md whose physics the plant does not implement yet (none left, issue 6).
NOT_YET: tuple[str, ...] = ()
EFFECTS = ("none",) + tuple(FAMILIES)
# (estimate) parameters of bench.md and their relative uncertainty (uniform +-).
PERTURB = {"spring_lbf_per_in": 0.20, "v_air0_mL": 0.15, "sonic_conductance_m3_per_s_Pa": 0.15,
           "deadband_lo_mV": 0.015, "deadband_hi_mV": 0.015, "spool_tau_s": 0.20, "orifice_area_in2": 0.10}


@dataclass
class Synth:
    recording: pd.DataFrame
    sidecar: dict
    truth: dict


def check_effect(effect: str) -> str:
    if effect not in EFFECTS:
        extra = (f" (not yet available, the plant has no physics for them: {', '.join(NOT_YET)})"
                 if NOT_YET else "")
        raise KitError(f"unknown effect; valid names: {', '.join(EFFECTS)}{extra}", field="--effect", value=effect)
    return effect


def _operating(rng: np.random.Generator, duration_s: float, bench: Bench = BENCH) -> dict:
    slope = float(rng.uniform(0.7, 1.6))
    icpt = float(rng.uniform(80.0, 120.0))
    n_changes = int(rng.integers(1, 3))
    times = np.sort(rng.uniform(0.25, 0.75, n_changes)) * duration_s
    changes = [{"t_s": round(float(t), 3), "slope_mL_per_mmHg": float(rng.uniform(0.7, 1.6)),
                "intercept_mL": float(rng.uniform(80.0, 120.0))} for t in times]
    rate = float(rng.uniform(45.0, 75.0))
    sv = float(rng.uniform(60.0, 90.0))
    # CHOICE: the operator sets the orifice for a mean pressure of 70-120 mmHg (the bench's operating
    # range, well below the 5 psi air limit): A = Q_mean sqrt(rho / (2 P_mean)) of the quadratic law.
    p_mean_Pa = float(rng.uniform(70.0, 120.0)) * PA_PER_MMHG
    q_mean_m3s = sv * rate / 60.0 / ML_PER_M3
    area_in2 = q_mean_m3s * math.sqrt(bench.loop.fluid_density_kg_m3 / (2.0 * p_mean_Pa)) / M_PER_IN ** 2
    return {"slope_mL_per_mmHg": slope, "intercept_mL": icpt, "setpoint_changes": changes,
            "pump_rate_bpm": rate, "stroke_volume_mL": sv, "systole_fraction": float(rng.uniform(0.28, 0.36)),
            "orifice_setting_in2": float(area_in2), "p_mean_target_mmHg": p_mean_Pa / PA_PER_MMHG}


def bench_with_factors(bench: Bench, op: dict, f: dict) -> Bench:
    """``bench`` at the operating point ``op`` with its (estimate) parameters scaled by ``f`` (PERTURB's keys)."""
    mb = replace(bench.membrane, spring_lbf_per_in=bench.membrane.spring_lbf_per_in * f["spring_lbf_per_in"])
    air = replace(bench.air, v_air0_mL=bench.air.v_air0_mL * f["v_air0_mL"])
    vv = replace(bench.valve, deadband_lo_mV=bench.valve.deadband_lo_mV * f["deadband_lo_mV"],
                 deadband_hi_mV=bench.valve.deadband_hi_mV * f["deadband_hi_mV"],
                 spool_tau_s=bench.valve.spool_tau_s * f["spool_tau_s"],
                 sonic_conductance_m3_per_s_Pa=bench.valve.sonic_conductance_m3_per_s_Pa
                 * f["sonic_conductance_m3_per_s_Pa"])
    lp = replace(bench.loop, pump_rate_bpm=op["pump_rate_bpm"], stroke_volume_mL=op["stroke_volume_mL"],
                 systole_fraction=op["systole_fraction"],
                 orifice_area_in2=op["orifice_setting_in2"] * f["orifice_area_in2"])
    return replace(bench, membrane=mb, air=air, valve=vv, loop=lp)


def _true_bench_of(bench: Bench, op: dict, f: dict, logger_input_noise: bool) -> Bench:
    """The true bench at ``op`` with factors ``f``, without the logger-only input noise if asked."""
    true = bench_with_factors(bench, op, f)
    if not logger_input_noise:
        true = replace(true, noise=replace(true.noise, flow_rms_Lmin=0.0, valve_readback_rms_mV=0.0))
    return true


def _true_bench(rng: np.random.Generator, op: dict, bench: Bench,
                logger_input_noise: bool = True) -> tuple[Bench, dict]:
    f = {k: float(1.0 + rng.uniform(-u, u)) for k, u in PERTURB.items()}
    true = _true_bench_of(bench, op, f, logger_input_noise)
    mb, air, vv, lp = true.membrane, true.air, true.valve, true.loop
    values = {"spring_lbf_per_in": mb.spring_lbf_per_in, "v_air0_mL": air.v_air0_mL,
              "sonic_conductance_m3_per_s_Pa": vv.sonic_conductance_m3_per_s_Pa,
              "deadband_lo_mV": vv.deadband_lo_mV, "deadband_hi_mV": vv.deadband_hi_mV,
              "spool_tau_s": vv.spool_tau_s, "orifice_area_in2": lp.orifice_area_in2}
    return true, {"factors": f, "values": values}


def _run(bench: Bench, op: dict, duration_s: float, seed: int, aug: np.ndarray, noise: bool,
         capture_ticks: Sequence[int] = ()):
    """The synth's closed loop at ``op``; ``capture_ticks``: ``run_closed_loop``'s (the state kept there)."""
    from ref.closed_loop import run_closed_loop

    ev = [(c["t_s"], CMD_SET_LINEAR, c["slope_mL_per_mmHg"], c["intercept_mL"], 0.0) for c in op["setpoint_changes"]]
    return run_closed_loop(duration_s, ev, bench=bench, seed=seed, initial_curve=(op["slope_mL_per_mmHg"],
                           op["intercept_mL"]), settle_s=SETTLE_S, n_sub=SYNTH_N_SUB, aug=aug, noise=noise,
                           capture_ticks=capture_ticks)


def _imprint(bench: Bench, op: dict, duration_s: float, seed: int, aug: np.ndarray, ref: pd.DataFrame) -> dict:
    return _imprint_of(_run(bench, op, duration_s, seed, aug, noise=False).logger, ref)


def _imprint_of(lo: pd.DataFrame, ref: pd.DataFrame) -> dict:
    """rms of a noiseless run's logger against the run without the effect, per channel."""
    return {ch: float(np.sqrt(np.mean((lo[ch].to_numpy() - ref[ch].to_numpy()) ** 2)))
            for ch in NOISE_CHANNELS + ("u_valve_mV",)}


def _noise_rms(bench: Bench) -> dict:
    n = bench.noise
    return {"p_fluid_mmHg": n.p_fluid_rms_mmHg, "p_air_mmHg": n.p_air_rms_mmHg, "w_mm": n.w_rms_mm}


def _ratio(imp: dict, noise: dict) -> float:
    return max(imp[ch] / noise[ch] for ch in NOISE_CHANNELS)


def beat_starts(q: np.ndarray) -> np.ndarray:
    """Indices where a noiseless pump flow ``q`` leaves zero (it is exactly 0 in diastole): the beat starts.
    The synth's own, from its own noiseless run: never the diagnosis's beat detection."""
    on = q > 0.0
    return np.flatnonzero(on[1:] & ~on[:-1]) + 1


def per_beat_rms(x: np.ndarray, starts: np.ndarray) -> float:
    """rms of ``x`` over its complete beats (``starts[k]`` to ``starts[k+1]``) with a least-squares quadratic in
    time taken out of each: a proxy of what is left of a residual once each beat is predicted from its own
    start (the per-beat footprint above). NaN with no complete beat."""
    parts = []
    for a, b in zip(starts[:-1], starts[1:]):
        seg = x[a:b]
        t = np.linspace(-1.0, 1.0, seg.size)
        parts.append(seg - np.polyval(np.polyfit(t, seg, 2), t))
    return float(np.sqrt(np.mean(np.concatenate(parts) ** 2))) if parts else float("nan")


def refit_bounds() -> tuple[np.ndarray, np.ndarray]:
    """The bounds of a refit of the PERTURB factors: 1 +- 2u each (as ``verify.synth_footprint`` bounds them)."""
    return (np.array([1.0 - 2.0 * u for u in PERTURB.values()]),
            np.array([1.0 + 2.0 * u for u in PERTURB.values()]))


def chord_jacobian(model, f0: np.ndarray) -> np.ndarray:
    """The chord refit's Jacobian of ``model`` at the factors ``f0``: central differences at FOOTPRINT_DF."""
    cols = []
    for i in range(len(PERTURB)):
        ends = [model(f0 + s * FOOTPRINT_DF * np.eye(len(PERTURB))[i]) for s in (1.0, -1.0)]
        cols.append((ends[0] - ends[1]) / (2.0 * FOOTPRINT_DF))
    return np.stack(cols, axis=1)


class Refit:
    """What a refit of the (estimate) factors leaves of an imprint at one operating point: a bounded least-squares
    refit of the 7 PERTURB factors (to 1 +- 2u, as ``verify.synth_footprint`` bounds them) of the noiseless
    closed loop without the effect to the one with it, on FOOTPRINT_CHANNELS relative to noise.
    ``footprints(logger)`` is the rms per measured channel (the largest) of its residual, as it is and per beat.

    CHOICE: a chord method: the Jacobian is taken once, by central differences at 1e-4, and every trust-region
    step is a real closed-loop run (about 35 runs a footprint where ``verify.synth_footprint`` takes ~160).
    The linear projection alone is not enough: a polytropic index or an exhaust asymmetry is absorbed by moves
    of 10-25 % along curved directions, where it left 4-8x what the nonlinear refit leaves (gas_polytropic
    seed 11: 0.17 against 0.04 x noise). A forward step of 1e-3 straddles the loop's non-smooth points (dead
    band, clamps) and gave directions off by up to 10x."""

    def __init__(self, bench: Bench, true_bench: Bench, op: dict, f: dict, duration_s: float, seed: int,
                 ref: pd.DataFrame) -> None:
        self.scale = dict(_noise_rms(bench), u_valve_mV=bench.noise.valve_readback_rms_mV)
        self.bench, self.noise, self.op, self.duration_s, self.seed = bench, true_bench.noise, op, duration_s, seed
        self.f0 = np.array([f[k] for k in PERTURB])
        self.ref = self.stack(ref)
        self.beats = beat_starts(ref["q_in_Lmin"].to_numpy()[::FOOTPRINT_STEP])  # the pump is the same in every run
        self.bounds = refit_bounds()

    @cached_property
    def jac(self) -> np.ndarray:
        return chord_jacobian(self.model, self.f0)

    def stack(self, lo: pd.DataFrame) -> np.ndarray:
        """FOOTPRINT_CHANNELS of a logger frame, every FOOTPRINT_STEP-th sample, relative to noise, end to end."""
        return np.concatenate([lo[ch].to_numpy()[::FOOTPRINT_STEP] / self.scale[ch] for ch in FOOTPRINT_CHANNELS])

    def model(self, x: np.ndarray) -> np.ndarray:
        """``stack`` of the noiseless closed loop without the effect at the (estimate) factors ``x``."""
        b = replace(bench_with_factors(self.bench, self.op, dict(zip(PERTURB, map(float, x)))), noise=self.noise)
        return self.stack(_run(b, self.op, self.duration_s, self.seed, np.zeros(N_AUG), noise=False).logger)

    def footprints(self, lo: pd.DataFrame) -> tuple[float, float]:
        """What the refit leaves of ``lo``'s imprint: the largest rms over the measured channels, of the
        residual as it is and with a quadratic per beat and channel taken out (``per_beat_rms``)."""
        from scipy.optimize import least_squares

        target = self.stack(lo)
        sol = least_squares(lambda x: self.model(x) - target, self.f0, jac=lambda x: self.jac,
                            bounds=self.bounds, x_scale=0.05, max_nfev=FOOTPRINT_NFEV)
        left = sol.fun.reshape(len(FOOTPRINT_CHANNELS), -1)
        chans = range(len(NOISE_CHANNELS))
        return (float(max(np.sqrt(np.mean(left[i] ** 2)) for i in chans)),
                float(max(per_beat_rms(left[i], self.beats) for i in chans)))


def _size(fam: Family, slot: int, true_bench: Bench, op: dict, duration_s: float, seed: int, sign: float,
          target: float, noise: dict, ref: pd.DataFrame) -> tuple[float, dict, pd.DataFrame]:
    """The slot value whose imprint is ``target`` x noise (within the family's plausible range), its imprint and
    the logger of its noiseless run."""
    aug = np.zeros(N_AUG)
    val = fam.trial * (sign if fam.signed else 1.0)
    for _ in range(3):  # secant on the (nearly linear) imprint: two or three runs suffice
        aug[slot] = val
        r = _ratio(_imprint(true_bench, op, duration_s, seed, aug, ref), noise)
        if r <= 0 or not math.isfinite(r):
            break
        new = float(np.clip(abs(val) * target / r, fam.lo, fam.hi)) * np.sign(val)
        if abs(new / val - 1.0) < 0.03:
            val = new
            break
        val = new
    aug[slot] = val
    lo = _run(true_bench, op, duration_s, seed, aug, noise=False).logger
    return val, _imprint_of(lo, ref), lo


def _floor(fam: Family, slot: int, val: float, lo_val: pd.DataFrame, true_bench: Bench, op: dict,
           duration_s: float, seed: int, goal: float, refit: Refit, which: int = 0,
           fps: tuple[float, float] | None = None,
           accept: float = 1.0) -> tuple[float, tuple[float, float], pd.DataFrame]:
    """``val`` (its noiseless run's logger ``lo_val``) enlarged within the plausible range until its footprint
    (``Refit.footprints``: ``which`` 0 the closed-loop one, 1 the per-beat one) is ``goal`` x noise (+-10 %),
    if it is below ``accept`` x goal; the value, both its footprints and its run's logger. ``fps``: both
    footprints of ``val`` if they are known already. The search is ``_enlarge``'s."""
    aug = np.zeros(N_AUG)
    last = {"lo": lo_val}

    def fp_at(v: float) -> float:
        aug[slot] = v
        last["lo"] = _run(true_bench, op, duration_s, seed, aug, noise=False).logger
        last["fps"] = refit.footprints(last["lo"])
        return last["fps"][which]

    fps = refit.footprints(lo_val) if fps is None else fps
    fp = fps[which]
    if fp >= accept * goal or fp <= 0 or not math.isfinite(fp):
        return val, fps, lo_val
    return _enlarge(fam, val, fp, goal, fp_at), last["fps"], last["lo"]


def _enlarge(fam: Family, val: float, fp: float, goal: float, fp_at) -> float:
    """``val`` (footprint ``fp``) enlarged within the family's range until ``fp_at(value)`` is ``goal`` (+-10 %).
    The footprint grows faster than the slot value once the refit's bounds bind, so the search is a power-law
    secant inside a bracket, not a one-sided secant; the last value tried is returned."""
    lo, fp_lo, hi, fp_hi = abs(val), fp, None, None
    mag = abs(val)
    for _ in range(8):
        if hi is None:
            mag = min(lo * goal / fp_lo, fam.hi)  # linear first guess, as the imprint's secant
        else:
            power = math.log(fp_hi / fp_lo) / math.log(hi / lo)
            mag = lo * (goal / fp_lo) ** (1.0 / max(power, 0.1))
        fp = fp_at(mag * np.sign(val))
        if 0.9 * goal <= fp <= 1.1 * goal or (fp < goal and mag >= fam.hi):
            break
        if fp < goal:
            lo, fp_lo = mag, fp
        else:
            hi, fp_hi = mag, fp
    return float(mag * np.sign(val))


def _beat_floor(fam: Family, slot: int, val: float, bench: Bench, true_bench: Bench, op: dict, f: dict,
                duration_s: float, seed: int, goal: float) -> tuple[float, float, bool]:
    """``val`` enlarged within the plausible range until its faithful per-beat footprint
    (``verify.synth_beat_replay``) is ``goal`` x noise (+-10 %), if it is below 0.9 x goal: the value, its
    per-beat footprint and whether it was enlarged."""
    from verify.synth_beat_replay import BeatReplay

    aug = np.zeros(N_AUG)
    last = {}

    def fp_at(v: float) -> float:
        aug[slot] = v
        last["fp"] = BeatReplay(bench, true_bench, op, f, duration_s, seed, aug).footprint()["footprint"]
        return last["fp"]

    fp = fp_at(val)
    if fp >= 0.9 * goal or fp <= 0 or not math.isfinite(fp):
        return val, fp, False
    new = _enlarge(fam, val, fp, goal, fp_at)
    return new, last["fp"], True


@dataclass(frozen=True)
class Draw:
    """One planted effect's own draws: its concealed size (imprint / noise), its sign and its channel."""

    effect: str
    target: float
    sign: float
    channel: str


def _draw(effect: str, rng: np.random.Generator, size_rel_noise: float | None = None) -> Draw:
    target = float(rng.uniform(*CONCEAL_RANGE))
    if size_rel_noise is not None:
        target = float(size_rel_noise)
    sign = 1.0 if rng.random() < 0.5 else -1.0
    return Draw(effect, target, sign, NOISE_CHANNELS[int(rng.integers(0, 3))])


@dataclass
class Floors:
    """Which footprint floors the sizing holds (``synthesize``'s arguments of the same names)."""

    footprint_floor: bool = True
    per_beat_floor: bool = False
    beat_floor: bool = False


def _sized(draw: Draw, bench: Bench, true_bench: Bench, op: dict, perturbed: dict, duration_s: float, seed: int,
           ref: pd.DataFrame, floors: Floors) -> dict:
    """One effect sized at one operating point (``ref``: its noiseless run without any effect): its slot, value,
    imprint and footprints, and whether it carries its drawn size there (``sized``)."""
    fam = FAMILIES[draw.effect]
    slot = CHANNEL_SLOTS[draw.effect][draw.channel] if draw.effect in CHANNEL_SLOTS else fam.slot
    noise, target = _noise_rms(bench), draw.target
    val, imp, lo = _size(fam, slot, true_bench, op, duration_s, seed, draw.sign, target, noise, ref)
    sized = target / REDRAW_FACTOR <= _ratio(imp, noise) <= target * REDRAW_FACTOR
    fp, fp_beat, fp_replay, enlarged = None, None, None, False
    if sized and floors.footprint_floor:
        refit = Refit(bench, true_bench, op, perturbed["factors"], duration_s, seed, ref)
        goal = target / REDRAW_FACTOR
        new, fps, lo = _floor(fam, slot, val, lo, true_bench, op, duration_s, seed, goal, refit)
        if floors.per_beat_floor:  # then what a prediction from each beat's start sees of that (the experiment)
            new, fps, lo = _floor(fam, slot, new, lo, true_bench, op, duration_s, seed, goal, refit,
                                  which=1, fps=fps, accept=0.9)
        if new != val:
            enlarged, val, imp = True, new, _imprint_of(lo, ref)
        fp, fp_beat = fps
        sized = (fp_beat if floors.per_beat_floor else fp) >= goal * 0.9
        if sized and floors.beat_floor:
            new, fp_replay, more = _beat_floor(fam, slot, val, bench, true_bench, op, perturbed["factors"],
                                               duration_s, seed, goal)
            if more:  # the closed-loop figures of the enlarged effect, for the truth
                a_new = np.zeros(N_AUG)
                a_new[slot] = new
                lo = _run(true_bench, op, duration_s, seed, a_new, noise=False).logger
                enlarged, val, imp = True, new, _imprint_of(lo, ref)
                fp, fp_beat = refit.footprints(lo)
            sized = fp_replay >= goal * 0.9
    return {"slot": int(slot), "val": float(val), "imp": imp, "fp": fp, "fp_beat": fp_beat, "fp_replay": fp_replay,
            "enlarged": enlarged, "sized": sized}


def _effect_truth(draw: Draw, sz: dict, noise: dict) -> dict:
    """A sized effect's entries of truth.json."""
    out: dict = {}
    if sz["fp"] is not None:
        out.update(footprint_rel_noise_refit=sz["fp"], footprint_beat_rel_noise_refit=sz["fp_beat"],
                   footprint_enlarged=sz["enlarged"])
    if sz["fp_replay"] is not None:
        out.update(footprint_beat_replay_rel_noise=sz["fp_replay"])
    fam, val, imp = FAMILIES[draw.effect], sz["val"], sz["imp"]
    params = {fam.param: float(val)}
    if draw.effect == "sensor_gain_offset":
        params = {"channel": draw.channel, "gain": float(val), "offset": 0.0}
    elif draw.effect in CHANNEL_SLOTS:
        params = {"channel": draw.channel, fam.param: float(val)}
    out.update(parameters=params, slot=sz["slot"], imprint_rms=imp,
               imprint_over_noise={ch: imp[ch] / noise[ch] for ch in NOISE_CHANNELS},
               size_rel_noise=_ratio(imp, noise), target_size_rel_noise=draw.target, concealment=fam.how)
    return out


def _size_all(draws: Sequence[Draw], seed: int, duration_s: float, bench: Bench, logger_input_noise: bool,
              op: dict, true_bench: Bench, perturbed: dict, floors: Floors) -> tuple[dict, Bench, dict, int, list]:
    """Every effect of ``draws`` sized at one operating point, redrawn (its own seeded stream, at most
    MAX_REDRAWS times) until each carries its drawn size there: the operating point, the true bench, its
    perturbation, the redraws taken and each effect's ``_sized``. Effects after one that does not carry its
    size are sized only at the last operating point."""
    for redraw in range(MAX_REDRAWS + 1):
        if redraw:  # its own stream: a recording sized on the first draw is as it always was
            rng_op = np.random.default_rng([seed, 6, redraw])
            op = _operating(rng_op, duration_s, bench)
            true_bench, perturbed = _true_bench(rng_op, op, bench, logger_input_noise)
        ref = _run(true_bench, op, duration_s, seed, np.zeros(N_AUG), noise=False).logger
        szs: list[dict] = []
        for d in draws:
            szs.append(_sized(d, bench, true_bench, op, perturbed, duration_s, seed, ref, floors))
            if not szs[-1]["sized"]:
                break
        if len(szs) == len(draws) and szs[-1]["sized"]:
            break
    for d in draws[len(szs):]:
        szs.append(_sized(d, bench, true_bench, op, perturbed, duration_s, seed, ref, floors))
    return op, true_bench, perturbed, redraw, szs


def synthesize(effect: str, seed: int, duration_s: float = 60.0, bench: Bench = BENCH,
               size_rel_noise: float | None = None, logger_input_noise: bool = True,
               footprint_floor: bool = True, per_beat_floor: bool = False, beat_floor: bool = False) -> Synth:
    """One synthetic recording with ``effect`` (a FAMILIES name or 'none') planted, and its truth.

    ``size_rel_noise`` overrides the seeded concealed size (imprint rms / noise rms), e.g. for a
    detection curve or a clearly visible effect in a test. ``logger_input_noise=False`` leaves out
    the logger-only noise on the diagnosis's inputs (flowmeter, valve read-back) and changes
    nothing else (the same seed gives the same plant, sensor noise and effect): an experiment on
    how much of the diagnosis's error floor those inputs cause (verify.diagnose.replay_floor).
    ``footprint_floor=False`` sizes by the imprint alone, as before session 6 (no enlargement of an
    effect the calibration absorbs): for measuring what a calibration absorbs. ``per_beat_floor=True``
    (an experiment, not the benchmark's sizing: see the per-beat CHOICE above) holds the floor for the
    per-beat footprint too. ``beat_floor=True`` (an experiment too, session 18) holds it for the faithful
    per-beat footprint (``verify.synth_beat_replay``: the nominal replayed beat by beat from the true start
    states, refitted) and records that footprint (``footprint_beat_replay_rel_noise``).
    """
    check_effect(effect)
    _check_duration(duration_s)
    rng = np.random.default_rng([seed, 6])
    op = _operating(rng, duration_s, bench)
    true_bench, perturbed = _true_bench(rng, op, bench, logger_input_noise)
    draw = _draw(effect, rng, size_rel_noise)
    noise = _noise_rms(bench)
    aug = np.zeros(N_AUG)
    truth = {"effect": effect, "seed": seed, "parameters": {}, "n_sub": SYNTH_N_SUB, "duration_s": duration_s,
             "operating": op, "perturbed": perturbed, "noise_rms": noise,
             "logger_input_noise": bool(logger_input_noise)}
    if effect != "none":
        op, true_bench, perturbed, redraw, (sz,) = _size_all(
            [draw], seed, duration_s, bench, logger_input_noise, op, true_bench, perturbed,
            Floors(footprint_floor, per_beat_floor, beat_floor))
        truth.update(operating=op, perturbed=perturbed, operating_redraws=redraw)
        truth.update(_effect_truth(draw, sz, noise))
        aug[sz["slot"]] = sz["val"]
    else:
        truth.update(size_rel_noise=0.0, concealment="no effect")
    return _record(true_bench, op, duration_s, seed, aug, bench, truth)


def synthesize_pair(first: str, second: str, seed: int, duration_s: float = 60.0, bench: Bench = BENCH,
                    size_rel_noise: float | None = None) -> Synth:
    """One synthetic recording with TWO effects planted (different FAMILIES names), for the forward search.

    Each is sized as ``synthesize`` sizes one (drawn size, footprint floor) at the same operating point, against
    the run without any effect, and both are planted: each alone is concealed, together they leave about
    sqrt(2) x as much. ``first`` takes the draws ``synthesize(first, seed)`` takes (the same operating point,
    plant, noise and size, if no redraw is needed), ``second`` its own stream ([seed, 7]). The truth names both
    (``effects``) and keeps each one's entries under ``planted``. ``size_rel_noise`` overrides both drawn sizes,
    as ``synthesize``'s does."""
    for e in (first, second):
        check_effect(e)
        if e == "none":
            raise KitError("a pair plants two effects, not 'none'", field="--effect", value=e)
    if first == second:
        raise KitError("a pair plants two different effects", field="--effect", value=f"{first}, {second}")
    _check_duration(duration_s)
    rng = np.random.default_rng([seed, 6])
    op = _operating(rng, duration_s, bench)
    true_bench, perturbed = _true_bench(rng, op, bench, True)
    draws = [_draw(first, rng, size_rel_noise), _draw(second, np.random.default_rng([seed, 7]), size_rel_noise)]
    op, true_bench, perturbed, redraw, szs = _size_all(draws, seed, duration_s, bench, True, op, true_bench,
                                                      perturbed, Floors())
    noise = _noise_rms(bench)
    aug = np.zeros(N_AUG)
    for sz in szs:
        aug[sz["slot"]] = sz["val"]
    truth = {"effect": f"{first}+{second}", "effects": [first, second], "seed": seed, "n_sub": SYNTH_N_SUB,
             "duration_s": duration_s, "operating": op, "perturbed": perturbed, "noise_rms": noise,
             "logger_input_noise": True, "operating_redraws": redraw,
             "sized": [bool(sz["sized"]) for sz in szs],
             "planted": [dict(effect=d.effect, **_effect_truth(d, sz, noise)) for d, sz in zip(draws, szs)]}
    return _record(true_bench, op, duration_s, seed, aug, bench, truth)


def _check_duration(duration_s: float) -> None:
    if not (5.0 <= duration_s <= 3600.0):
        raise KitError("duration must be 5-3600 s", field="--duration", value=duration_s)


def _record(true_bench: Bench, op: dict, duration_s: float, seed: int, aug: np.ndarray, bench: Bench,
            truth: dict) -> Synth:
    """The noisy closed-loop run with ``aug`` planted, its recording, sidecar and ``truth``."""
    run = _run(true_bench, op, duration_s, seed, aug, noise=True)
    rec = run.recording()
    sidecar = {
        "format": "compliance-recording/1", "sample_rate_hz": float(bench.logger.sample_rate_Hz),
        "pump": {"rate_bpm": op["pump_rate_bpm"], "systole_fraction": op["systole_fraction"],
                 "stroke_volume_mL": op["stroke_volume_mL"]},
        "orifice_area_in2": op["orifice_setting_in2"], "supply_pressure_psi": bench.valve.supply_psi_gauge,
        "fluid": "synthetic (ref.closed_loop plant)",
        "source": f"compliance synth --seed {seed}",
        "notes": ("Synthetic recording: plant of bench.md with its (estimate) parameters perturbed within their "
                  "uncertainty, float controller, sensor noise, 512 Hz logger and DAQ. If a left-out effect was "
                  "planted it is concealed: sized so its imprint (difference of noiseless runs with and "
                  "without it) stays below each measured channel's sensor noise, or, where a calibration of "
                  "the estimate parameters absorbs most of it, so that what such a calibration leaves does; "
                  "the loop regulates the volume it would disturb. What was planted is only in truth.json "
                  "beside this file."),
    }
    return Synth(recording=rec, sidecar=sidecar, truth=truth)


def slot_value(truth: dict) -> float:
    """The augmentation slot value a truth records (0 for no effect)."""
    if truth["effect"] == "none":
        return 0.0
    p = truth["parameters"]
    return float(p["gain"] if truth["effect"] == "sensor_gain_offset" else p[FAMILIES[truth["effect"]].param])


def replay_truth(truth: dict, *, effect: bool = True, noise: bool = True, bench: Bench = BENCH) -> pd.DataFrame:
    """The recording a ``synthesize`` (or ``synthesize_pair``) truth describes, run again from it: with its
    planted effects or without them (``effect``), with the sensor and DAQ noise or noiseless (``noise``); the
    same plant, operating point, seed and logger. With both true it is the synthesised recording, bit for bit
    (a test holds it to that). For analyses of a benchmark case (``verify.benchmarks.chamber_visible``), never
    for a recording a diagnosis is scored on."""
    op = truth["operating"]
    true_bench = _true_bench_of(bench, op, truth["perturbed"]["factors"], truth.get("logger_input_noise", True))
    aug = np.zeros(N_AUG)
    if effect and truth["effect"] != "none":
        for one in truth.get("planted", [truth]):  # a pair's truth keeps each effect's entries under planted
            aug[int(one["slot"])] = slot_value(one)
    run = _run(true_bench, op, float(truth["duration_s"]), int(truth["seed"]), aug, noise=noise)
    return run.recording(add_noise=noise)


def write_synth(s: Synth, out_dir: str | Path, fmt: str = "csv", name: str = "recording") -> Path:
    """Write the recording (csv+json, parquet or tdms) and truth.json into ``out_dir``, as one set
    (``ref.atomic.atomic_dir``: a failed write leaves the old set); the recording's path."""
    from ref.atomic import atomic_dir, write_json
    from ref.recording import write_recording

    if fmt not in ("csv", "parquet", "tdms"):
        raise KitError("format must be csv, parquet or tdms", field="--format", value=fmt)
    out = Path(out_dir)
    with atomic_dir(out) as stage:
        write_recording(s.recording, s.sidecar, stage / f"{name}.{fmt}")
        write_json(stage / "truth.json", s.truth)
    return out / f"{name}.{fmt}"
