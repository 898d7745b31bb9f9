"""The compliance chamber of bench.md as a diagnosis nominal model, replaying a bench recording.

Inputs are measured and used as they are: the logged pump flow ``q_in`` and
valve command ``u_valve``. Each shooting window (one beat) starts from the
measured state (``w``, ``p_air``; the engine refines both start values) and
predicts ``p_fluid``, ``p_air``, ``w`` and the membrane pressure difference
``P_f - P_a`` through the plant's own right-hand side (``ref.plant.rhs``, so
the effect families' physics is the plant's: each chamber augmentation writes
its ``aug`` slot). The scheme is NOT the synthesis's: one Heun step per two logger
samples (3.9 ms; valve flow averaged over the logged commands in effect during
the step, the spool lag as a delay) against the plant's RK4 with kink cuts per 2 ms controller tick.
Calibrated: the bench's *(estimate)* parameters (spring, Va0, valve C, dead
band, orifice area, spool tau). Sensor gain/offset slots are applied here in
the measurement layer (and inverted on the measured start state), as are the
sensor_lag slots (a Tustin first-order lag of the predicted channel, settled at
each window start) and the channel_skew slots (the prediction read ``s`` later,
``x + s dx/dt``). The command-side families act on the replayed spool: the
pneumatic_line delay shifts when each tick's command acts, valve_hysteresis
passes the commands through the play. With fluid_inertance the outlet flow is a
third replayed state, quasi-static at each window start. The logged command is
also evidence the fit does not use (``side_evidence``, ``_chamber_command``): it
shows whether the controller saw ``w`` and ``p_fluid`` as they were logged.
Never: read files, fit parameters, or know a family by name.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from numba import njit

from ref.bench_params import BENCH, ML_PER_M3, M_PER_IN, N_PER_LBF, PA_PER_MMHG
from ref.errors import KitError
from verify.diagnose import pump_waveform, signals
from verify.diagnose.augmentations.sensor_lag import _lag_windows
from verify.diagnose.base import Augmentation, HookContext, NominalModel, Param, Prepared
from verify.diagnose.nominal import _chamber_command as chamber_command


from ref.plant import (NX, X_PA_Pa, X_QOUT_m3s, X_W_mm, fluid_pressure_Pa, membrane_dp_Pa,
                       quasi_static_outflow_m3s, rhs, rhs_open, valve_openings)
from ref.plant_params import (A_GAIN_REL_AIR, A_GAIN_REL_DEFL, A_GAIN_REL_FLUID, A_INERTANCE_Pa_s2_per_m3,
                              A_LAG_TAU_AIR_s, A_LAG_TAU_DEFL_s, A_LAG_TAU_FLUID_s, A_OFFSET_AIR_mmHg,
                              A_OFFSET_DEFL_mm, A_OFFSET_FLUID_mmHg, A_PNEU_DELAY_s, A_SERIES_R_Pa_s_per_m3,
                              A_SKEW_AIR_s, A_SKEW_DEFL_s, A_SKEW_FLUID_s, A_SUPPLY_DROOP_REL, A_VALVE_BACKLASH_mV,
                              N_AUG, P_DB_HI_mV, P_DB_LO_mV, P_INV_EXH_SPAN, P_INV_SUP_SPAN, P_K_EL_Pa_per_mm,
                              P_P_ATM_Pa, P_U_MAX_mV, P_VA0_m3, P_VALVE_C, P_VM_C1, pack_plant, set_orifice_area)

PF, PA, W, DP = "p_fluid_mmHg", "p_air_mmHg", "w_mm", "dp_membrane_mmHg"
Q, U = "q_in_mLs", "u_valve_mV"
MIN_BEATS = 8
# the logger-rate columns the command check (_chamber_command) replays the controller from, besides the
# command itself (aux "u_raw")
RAW_COLUMNS = ("t_s", "w_mm", "p_fluid_mmHg", "p_air_mmHg", "slope_mL_per_mmHg", "intercept_mL")
GAIN_SLOT = {PF: (A_GAIN_REL_FLUID, A_OFFSET_FLUID_mmHg), PA: (A_GAIN_REL_AIR, A_OFFSET_AIR_mmHg),
             W: (A_GAIN_REL_DEFL, A_OFFSET_DEFL_mm)}


# EXPERIMENT (session 15, docs/synth.md): replay each beat's pump flow from bench.md's half-sine fitted to the
# logged flow (verify.diagnose.pump_waveform) instead of the logged flow with the flowmeter's noise. Off: the
# committed benchmark and threshold are the logged flow's; verify.benchmarks.chamber_pump_input turns it on.
PUMP_WAVEFORM = False
# CHOICE (session 16): the beats around a set-point change are replayed and used like any other. Until session 15
# the beat holding a change and the next were left out: an early replay, before the exact spool and tick
# placement, failed there by several mmHg. Re-measured on none 7600 (changes at 17.1 and 17.3 s), the two beats
# leave 1.2-1.5 x the noise estimate on the pressures and 1.3-3.0 on w, where the other beats leave a median of
# 1.1-1.2 and 1.8 (at most 1.8 and 3.2). Those beats swing the valve across its range, so they are where a supply
# that droops with the opening shows: supply_droop 3201, answered `none` with them left out, is named with them
# (held-out improvement 34 %, BIC -819). True restores the old windows (the committed rows before session 16;
# docs/synth.md has the benchmark run again with them).
SKIP_SETPOINT_BEATS = False

NS = 4  # spool sub-points per model step (midpoint rule on the exact spool trajectory)


@njit(cache=True, nogil=True)
def _tick_command(m, u_raw, t0_s, h, phase_s, tick_s):  # pragma: no cover
    """Command of controller tick m: the first logged sample inside it (the logger is the faster clock)."""
    b0 = phase_s + m * tick_s
    j = int(np.ceil((b0 - t0_s) / h - 1e-9))
    j = min(max(j, 0), u_raw.size - 1)
    if t0_s + j * h < b0 + tick_s or j == 0:
        return u_raw[j]
    return 0.5 * (u_raw[j - 1] + u_raw[j])


@njit(cache=True, nogil=True)
def _spool_grid(u_raw, t0_s, h, dt, n, tau_s, phase_s, tick_s, delay_s, backlash_mV, out):  # pragma: no cover
    """Exact first-order spool response to the piecewise-constant tick commands, at NS points per step.

    The plant's command-side families (ref.plant.advance_tick): valve_hysteresis passes each tick's
    command through a play of width ``backlash_mV``; pneumatic_line makes tick m's command act from
    ``phase + m tick + delay_s`` (both 0 in the nominal model)."""
    half = 0.5 * backlash_mV
    m = int(np.floor((t0_s - phase_s - delay_s) / tick_s))
    u = _tick_command(m, u_raw, t0_s, h, phase_s, tick_s)
    ub = u
    s = u
    ts = t0_s
    for i in range(n):
        for q in range(NS):
            t = t0_s + i * dt + (q + 0.5) * dt / NS
            while phase_s + delay_s + (m + 1) * tick_s <= t:
                b = phase_s + delay_s + (m + 1) * tick_s
                if tau_s > 0.0:
                    s = u + (s - u) * np.exp(-(b - ts) / tau_s)
                else:
                    s = u
                ts = b
                m += 1
                u = _tick_command(m, u_raw, t0_s, h, phase_s, tick_s)
                if backlash_mV != 0.0:
                    ub = min(max(ub, u - half), u + half)
                    u = ub
            if tau_s > 0.0:
                s = u + (s - u) * np.exp(-(t - ts) / tau_s)
            else:
                s = u
            ts = t
            out[i, q] = s


@njit(cache=True, nogil=True)
def _stage(x, spool, i, q, prm, aug, f, tmp, n_int):  # pragma: no cover
    """Right-hand side with the valve flow averaged over the step's spool sub-points.

    The command jitters across the dead band every tick, so the flow of each sub-point's spool
    position is computed, not the flow of an averaged command (the rhs is affine in the mass flow).
    ``n_int``: integrated states (w, P_a; + the outlet flow with fluid_inertance).
    """
    for j in range(n_int):
        f[j] = 0.0
    for k in range(NS):
        rhs(0.0, x, spool[i, k], q, prm, aug, tmp)
        for j in range(n_int):
            f[j] += tmp[j] / NS


@njit(cache=True, nogil=True)
def _mean_openings(spool, n, prm, s_sup, s_exh):  # pragma: no cover
    """Each step's supply and exhaust openings averaged over its spool sub-points."""
    for i in range(n):
        a = 0.0
        e = 0.0
        for k in range(NS):
            s_k, e_k = valve_openings(spool[i, k], prm)
            a += s_k
            e += e_k
        s_sup[i] = a / NS
        s_exh[i] = e / NS


@njit(cache=True, nogil=True)
def _replay(q_m3s, u_raw, t0_s, w0, pa0_Pa, starts, ends, prm, aug, tau_s, phase_s, tick_s, dt, w_out, pa_out,
            pel_out, delay_s, backlash_mV):  # pragma: no cover
    """Heun steps of the model grid (every other logged sample) in each window; both stages use the
    step's sub-point spool positions (the spool is integrated exactly, not through Heun). With
    fluid_inertance the outlet flow is a third state, started quasi-static at each window start."""
    x = np.zeros(NX)
    x1 = np.zeros(NX)
    f1 = np.zeros(NX)
    f2 = np.zeros(NX)
    tmp = np.zeros(NX)
    n = q_m3s.size
    spool = np.empty((n, NS))
    _spool_grid(u_raw, t0_s, 0.5 * dt, dt, n, tau_s, phase_s, tick_s, delay_s, backlash_mV, spool)
    inert = aug[A_INERTANCE_Pa_s2_per_m3] != 0.0
    n_int = 3 if inert else 2
    # The rhs is affine in each valve opening (ref.plant.rhs_open) unless the supply droops with the
    # opening: then one rhs at the step's mean openings is the mean of the sub-points' rhs (to rounding),
    # and the replay takes a third of the time. With supply_droop every sub-point's rhs is computed (_stage).
    per_point = aug[A_SUPPLY_DROOP_REL] != 0.0
    s_sup = np.zeros(n)
    s_exh = np.zeros(n)
    if not per_point:
        _mean_openings(spool, n, prm, s_sup, s_exh)
    for k in range(starts.size):
        i0 = starts[k]
        i1 = ends[k]
        x[X_W_mm] = w0[k]
        x[X_PA_Pa] = pa0_Pa[k]
        if inert:  # the outlet flow starts quasi-static at the window start
            x[X_QOUT_m3s] = quasi_static_outflow_m3s(fluid_pressure_Pa(x, prm, aug), q_m3s[i0], prm, aug)
        w_out[i0] = x[X_W_mm]
        pa_out[i0] = x[X_PA_Pa]
        pel_out[i0] = membrane_dp_Pa(x, q_m3s[i0], prm, aug)
        for i in range(i0, i1 - 1):
            if per_point:
                _stage(x, spool, i, q_m3s[i], prm, aug, f1, tmp, n_int)
            else:
                rhs_open(x, s_sup[i], s_exh[i], q_m3s[i], prm, aug, f1)
            for j in range(n_int):
                x1[j] = x[j] + dt * f1[j]
            if per_point:
                _stage(x1, spool, i, q_m3s[i + 1], prm, aug, f2, tmp, n_int)
            else:
                rhs_open(x1, s_sup[i], s_exh[i], q_m3s[i + 1], prm, aug, f2)
            for j in range(n_int):
                x[j] += 0.5 * dt * (f1[j] + f2[j])
            w_out[i + 1] = x[X_W_mm]
            pa_out[i + 1] = x[X_PA_Pa]
            pel_out[i + 1] = membrane_dp_Pa(x, q_m3s[i + 1], prm, aug)


def tick_phase_s(t_s: np.ndarray, u_mV: np.ndarray, tick_s: float) -> float:
    """Where the controller's ticks fall on the logger's clock (seconds, modulo one tick).

    The logger samples slightly faster than the tick, so now and then two consecutive samples fall in
    one tick and read the same command (up to read-back noise) while samples in different ticks
    differ by the command's tick-to-tick jitter; the phase that puts the smallest differences inside
    single ticks is taken (grid search over 0.01 ms).
    """
    du = np.abs(np.diff(u_mV))
    best, best_score = 0.0, np.inf
    for ph in np.arange(0.0, tick_s, 1e-5):
        k = np.floor((t_s - ph) / tick_s)
        same = k[1:] == k[:-1]
        if not same.any():
            continue
        score = float(np.mean(du[same]))
        if score < best_score:
            best, best_score = float(ph), score
    return best


def _centred(x: np.ndarray) -> np.ndarray:
    """[1/4, 1/2, 1/4] average at every other sample (the ends use the nearest samples)."""
    xp = np.concatenate([x[:1], x, x[-1:]])
    y = 0.25 * xp[:-2] + 0.5 * xp[1:-1] + 0.25 * xp[2:]
    return y[0::2]


def _noise_sd(x: np.ndarray) -> float:
    """White-noise rms from second differences (robust MAD; the signals' own curvature is far smaller)."""
    d2 = np.diff(x, 2)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))


class Chamber(NominalModel):
    name = "chamber"
    title = "compliance chamber of bench.md (membrane, air chamber, ISO 6358 valve, orifice) driven by q_in and u"
    description = (
        "The bench's nominal plant (bench.md): membrane force balance P_f = P_a + k w/A0, volume balance "
        "dVm/dt = Q_in - Q_out with the quadratic orifice, isothermal air chamber Va = Va0 - Vm(w) filled and "
        "vented by the proportional valve (ISO 6358, dead band, first-order spool). It is driven by the "
        "logged pump flow and valve command; each beat is predicted from the measured deflection and air "
        "pressure at its onset, so the air chamber's integration of small flow errors cannot drift over "
        "the record. Predicted: p_fluid, p_air, w and P_f - P_a (where a loop-compensated effect shows).")
    inputs = (Q, U)
    outputs = (PF, PA, W, DP)
    units = {PF: "mmHg", PA: "mmHg", W: "mm", DP: "mmHg", Q: "mL/s", U: "mV"}
    hooks = {"plant_aug": "float64[N_AUG] augmentation vector of ref.plant_params (a family sets its A_* slot)"}
    # the chamber's own sensor_gain_offset family works through the plant's aug slots (hook plant_aug);
    # the lumped-loop one (output hook) must not apply here, so no channel is listed for it.
    gain_identifiable_channels = ()
    slot_gain_channels = (PF, PA, W)
    # the chamber's sensor_lag and channel_skew families (plant_aug slots): one hypothesis per channel
    slot_lag_channels = (PF, PA, W)
    slot_skew_channels = (PF, PA, W)
    lag_channels = ()
    skew_channels = ()
    shooting_beats = 1
    n_states = 2
    threshold_file = "chamber.json"
    # CHOICE: held-out improvements are profiled over the calibration's parameters (engine.compare). The
    # held-out beats, often at another set point, resolve 0.2-2 % errors in valve C and the dead band the
    # training beats leave (a 1.6 % error in C alone gives a held-out chi2 of 30 where the truth gives 1.4),
    # so unprofiled, any family's refit buys up to 20 % on recordings without an effect by moving them.
    profile_heldout = True
    max_nfev = 20  # least-squares iterations per fit (each start is close: the bench values or the last fit)

    def prepare(self, recording) -> Prepared:
        df = recording.data
        src = str(getattr(recording, "path", "<memory>"))
        t = df["t_s"].to_numpy(float)
        # the sidecar's rate, else the median sample spacing (only computed then: a one-row file has none)
        fs = float(recording.sidecar["sample_rate_hz"]) if "sample_rate_hz" in recording.sidecar \
            else 1.0 / float(np.median(np.diff(t))) if t.size > 1 else 1.0
        # CHOICE: the model runs at half the logger rate (256 Hz): outputs are centred [1/4, 1/2, 1/4]
        # averages at every other sample (timing kept, noise x0.61). The valve flow is NOT computed from
        # an averaged command: the command jitters across the dead band every tick, so the flow is the
        # sum of the flows of each controller tick's command during the step, the ticks placed on the
        # logger's clock from the command itself (tick_phase_s).
        if t.size < max(64, int(4.0 * fs)):  # under 4 s cannot hold the beats needed
            raise KitError(f"{t.size} samples ({t[-1] - t[0]:.2f} s): too short for the diagnosis, which needs at "
                           f"least {MIN_BEATS} complete beats", file=src, field="t_s")
        q_logged_mLs = df["q_in_Lmin"].to_numpy(float) * (1000.0 / 60.0)
        q = _centred(q_logged_mLs)
        pump = None
        if PUMP_WAVEFORM:
            # the beats from the model-grid flow: at the logger's rate the noise crosses the 30 % level again on
            # a long systole's falling flank, and beat_onsets takes that for an upstroke (2 and 6 extra in two of six
            # 60 s records checked)
            pump = pump_waveform.fit_pump(t, q_logged_mLs, 2 * signals.beat_onsets(q, fs / 2.0))
            q = _centred(pump.q)
        u_raw = df["u_valve_mV"].to_numpy(float)
        m = (u_raw.size - 1) // 2
        u = 0.5 * (u_raw[0:2 * m:2] + u_raw[1:2 * m:2])  # model-grid command (figures, regime bins)
        pf = _centred(df["p_fluid_mmHg"].to_numpy(float))[:m]
        pa = _centred(df["p_air_mmHg"].to_numpy(float))[:m]
        w = _centred(df["w_mm"].to_numpy(float))[:m]
        q = q[:m]
        t_raw = t
        t = t[0:2 * m:2]
        fs = fs / 2.0
        en = df["enabled"].to_numpy()[0:2 * m:2]
        beats = signals.beat_onsets(q, fs)
        edge = int(0.05 * fs)
        beats = beats[(beats >= edge) & (beats < q.size - edge)]
        if beats.size < MIN_BEATS + 1:
            raise KitError(f"found {max(beats.size - 1, 0)} complete beats in the pump flow; the diagnosis needs "
                           f"at least {MIN_BEATS}", file=src, field="q_in_Lmin")
        if not np.all(en[beats[0]:beats[-1]] == 1):
            raise KitError("the controller is disabled during the beats the diagnosis uses; the chamber nominal "
                           "replays only enabled stretches", file=src, field="enabled",
                           row=int(beats[0] + np.argmax(en[beats[0]:beats[-1]] != 1)) + 1)
        dq = np.gradient(q, 1.0 / fs)
        skip = np.zeros(beats.size - 1, dtype=bool)
        skip[0] = True  # CHOICE: the first beat has no preceding command history in the record
        if SKIP_SETPOINT_BEATS:  # the windows before session 16 (see there)
            sp = np.stack([df["slope_mL_per_mmHg"].to_numpy(float)[0:2 * m:2],
                           df["intercept_mL"].to_numpy(float)[0:2 * m:2]])
            for c in np.flatnonzero(np.any(np.diff(sp, axis=1) != 0, axis=0)) + 1:
                k = int(np.searchsorted(beats, c, side="right")) - 1
                skip[max(k, 0):k + 2] = True
        noise = {PF: _noise_sd(pf), PA: _noise_sd(pa), W: _noise_sd(w), DP: _noise_sd(pf - pa)}
        area = float(recording.sidecar.get("orifice_area_in2", BENCH.loop.orifice_area_in2))
        return Prepared(
            t_s=t, fs_hz=fs, inputs={Q: q, U: u}, outputs={PF: pf, PA: pa, W: w, DP: pf - pa},
            regime={PF: pf, PA: pa, W: w, DP: pf - pa, Q: q, "dq_dt_mLs2": dq, U: u}, beat_starts=beats,
            noise_sd=noise, bandwidth_hz={PF: 500.0, PA: 500.0, W: 500.0, DP: 500.0}, source=src,
            meta={"orifice_area_in2": area, "fs_recording_hz": 2.0 * fs,
                  "skipped_beats": [int(k) for k in np.flatnonzero(skip)], "t0_s": float(t_raw[0]),
                  **({"pump_input": pump.summary()} if pump is not None else {}),
                  "tick_phase_s": tick_phase_s(t_raw[:20000], u_raw[:20000], BENCH.controller.ts_s)},
            aux={"q_m3s": np.ascontiguousarray(q / ML_PER_M3), "u_raw": np.ascontiguousarray(u_raw), "skip_beat": skip,
                 **{f"raw:{c}": df[c].to_numpy(float) for c in RAW_COLUMNS}})

    def windows(self, data: Prepared, beats: Sequence[int]) -> list[tuple[int, int]]:
        """One window per beat, without the beats around a set-point change (see prepare)."""
        skip = data.aux.get("skip_beat")
        b = data.beat_starts
        return [(int(b[k]), int(b[k + 1])) for k in beats if skip is None or not skip[k]]

    def parameters(self, data: Prepared) -> list[Param]:
        b, vv = BENCH, BENCH.valve
        a0 = float(data.meta["orifice_area_in2"])
        # CHOICE: the spring (estimate) is held at the bench value: its elastic pressure k w/A0 is below
        # 0.1 mmHg over the whole deflection range, under what one record identifies (sigma ~ value),
        # and fitting it costs an eighth of the diagnosis time.
        return [
            Param("v_air0_mL", "mL", b.air.v_air0_mL, 250.0, 900.0, "air volume at w = 0 (estimate)", 50.0),
            Param("valve_C_m3_per_s_Pa", "m^3/(s Pa)", vv.sonic_conductance_m3_per_s_Pa, 2e-9, 5e-8,
                  "valve sonic conductance at full opening (estimate)", 1e-9),
            Param("deadband_lo_mV", "mV", vv.deadband_lo_mV, 2150.0, 2405.0, "dead band low edge (estimate)", 10.0),
            Param("deadband_hi_mV", "mV", vv.deadband_hi_mV, 2410.0, 2650.0, "dead band high edge (estimate)", 10.0),
            Param("orifice_area_in2", "in^2", a0, 0.5 * a0, 1.6 * a0, "orifice equivalent area (estimate)",
                  0.001),
            Param("spool_tau_s", "s", vv.spool_tau_s, 5e-5, 8e-3, "spool time constant (estimate)", 2e-4),
        ]

    def plant_vectors(self, theta: Mapping[str, float], data: Prepared,
                      augmentations: Sequence[Augmentation], ctx: HookContext) -> tuple[np.ndarray, np.ndarray]:
        prm = pack_plant(BENCH)
        a0 = prm[P_VM_C1] * 1e3
        prm[P_K_EL_Pa_per_mm] = theta.get("spring_lbf_per_in", BENCH.membrane.spring_lbf_per_in) * N_PER_LBF \
            / M_PER_IN * 1e-3 / a0
        prm[P_VA0_m3] = theta["v_air0_mL"] / ML_PER_M3
        prm[P_VALVE_C] = theta["valve_C_m3_per_s_Pa"]
        prm[P_DB_LO_mV] = theta["deadband_lo_mV"]
        prm[P_DB_HI_mV] = theta["deadband_hi_mV"]
        prm[P_INV_SUP_SPAN] = 1.0 / (prm[P_U_MAX_mV] - prm[P_DB_HI_mV])
        prm[P_INV_EXH_SPAN] = 1.0 / prm[P_DB_LO_mV]
        set_orifice_area(prm, theta["orifice_area_in2"] * M_PER_IN ** 2)
        aug = np.zeros(N_AUG)
        for a in augmentations:
            aug = a.apply("plant_aug", aug, _local(theta, a.key), ctx)
        return prm, aug

    def predict(self, theta: Mapping[str, float], data: Prepared, augmentations: Sequence[Augmentation],
                windows: Sequence[tuple[int, int]], x0_offset: np.ndarray | None = None) -> dict[str, np.ndarray]:
        ctx = HookContext(data=data, dt_s=1.0 / data.fs_hz, windows=windows)
        prm, aug = self.plant_vectors(theta, data, augmentations, ctx)
        starts = np.array([w[0] for w in windows], dtype=np.int64)
        ends = np.array([w[1] for w in windows], dtype=np.int64)
        g_w, o_w = 1.0 + aug[A_GAIN_REL_DEFL], aug[A_OFFSET_DEFL_mm]
        g_a, o_a = 1.0 + aug[A_GAIN_REL_AIR], aug[A_OFFSET_AIR_mmHg]
        g_f, o_f = 1.0 + aug[A_GAIN_REL_FLUID], aug[A_OFFSET_FLUID_mmHg]
        w0 = (data.outputs[W][starts] - o_w) / g_w
        pa0 = (data.outputs[PA][starts] - o_a) / g_a
        if x0_offset is not None:
            off = np.asarray(x0_offset, float)
            w0 = w0 + off[:, 0] * 0.02
            pa0 = pa0 + off[:, 1] * 0.3
        n = data.n
        w_t = np.full(n, np.nan)
        pa_t = np.full(n, np.nan)
        pel = np.full(n, np.nan)
        # the measurement layer's lag and skew are applied to the predictions below, not in the replay
        aug_dyn = aug.copy()
        aug_dyn[[A_LAG_TAU_FLUID_s, A_LAG_TAU_AIR_s, A_LAG_TAU_DEFL_s]] = 0.0
        _replay(data.aux["q_m3s"], data.aux["u_raw"], float(data.meta["t0_s"]), np.ascontiguousarray(w0),
                np.ascontiguousarray(pa0 * PA_PER_MMHG + prm[P_P_ATM_Pa]), starts, ends, prm, aug_dyn,
                float(theta["spool_tau_s"]), float(data.meta["tick_phase_s"]), BENCH.controller.ts_s, ctx.dt_s,
                w_t, pa_t, pel, float(aug[A_PNEU_DELAY_s]), float(aug[A_VALVE_BACKLASH_mV]))
        pa_g = (pa_t - prm[P_P_ATM_Pa]) / PA_PER_MMHG
        pf_t = pa_g + pel / PA_PER_MMHG
        if aug[A_SERIES_R_Pa_s_per_m3] != 0.0:
            pf_t = pf_t + aug[A_SERIES_R_Pa_s_per_m3] * data.aux["q_m3s"] / PA_PER_MMHG
        # sensor_lag (the plant lags the sensed channel, before gain/offset) and channel_skew (the
        # logger samples the channel late by s: y(t) = x(t + s), to first order x + s dx/dt)
        for slot_lag, slot_skew, ch in ((A_LAG_TAU_FLUID_s, A_SKEW_FLUID_s, PF), (A_LAG_TAU_AIR_s, A_SKEW_AIR_s, PA),
                                        (A_LAG_TAU_DEFL_s, A_SKEW_DEFL_s, W)):
            if aug[slot_lag] == 0.0 and aug[slot_skew] == 0.0:
                continue
            x = {PF: pf_t, PA: pa_g, W: w_t}[ch]
            if aug[slot_lag] > 0.0:
                y = np.full_like(x, np.nan)
                _lag_windows(np.ascontiguousarray(x), float(aug[slot_lag]), ctx.dt_s, starts, ends, y)
                x = y
            if aug[slot_skew] != 0.0:
                x = _skew_windows(x, float(aug[slot_skew]), ctx.dt_s, windows)
            if ch == PF:
                pf_t = x
            elif ch == PA:
                pa_g = x
            else:
                w_t = x
        pf_m = g_f * pf_t + o_f
        pa_m = g_a * pa_g + o_a
        return {PF: pf_m, PA: pa_m, W: g_w * w_t + o_w, DP: pf_m - pa_m}

    def side_evidence(self, data: Prepared, windows: Sequence[tuple[int, int]],
                      base: tuple[Mapping[str, float], Sequence[Augmentation]],
                      cand: tuple[Mapping[str, float], Sequence[Augmentation]]) -> dict | None:
        """The logged valve command's verdict between two hypotheses' skews of p_fluid and w (_chamber_command):
        the controller reads those two channels, so the command shows whether it saw them as logged."""
        ctx = HookContext(data=data, dt_s=1.0 / data.fs_hz, windows=windows)
        skews = []
        for theta, augs in (base, cand):
            _prm, aug = self.plant_vectors(theta, data, augs, ctx)
            skews.append((float(aug[A_SKEW_FLUID_s]), float(aug[A_SKEW_DEFL_s])))
        chk = chamber_command.skew_check(*self.command_inputs(data), skews[0], skews[1],
                                         self.spans_s(data, windows))
        return None if chk is None else chk.as_dict()

    @staticmethod
    def command_inputs(data: Prepared) -> tuple[dict[str, np.ndarray], float]:
        """The logger-rate columns and the tick phase ``_chamber_command.skew_check`` replays the controller from."""
        return ({c: data.aux[f"raw:{c}"] for c in RAW_COLUMNS} | {U: data.aux["u_raw"]},
                float(data.meta["tick_phase_s"]))

    @staticmethod
    def spans_s(data: Prepared, windows: Sequence[tuple[int, int]]) -> list[tuple[float, float]]:
        """The windows as (first, last) sample times, seconds."""
        return [(float(data.t_s[a]), float(data.t_s[b - 1])) for a, b in windows]


def _skew_windows(x: np.ndarray, s: float, dt: float, windows: Sequence[tuple[int, int]]) -> np.ndarray:
    """``x(t + s)`` inside each window, to first order (``x + s dx/dt``, central differences)."""
    y = np.array(x, dtype=float)
    for i0, i1 in windows:
        if i1 - i0 >= 2:
            seg = x[i0:i1]
            y[i0:i1] = seg + s * np.gradient(seg, dt)
    return y


def _local(theta: Mapping[str, float], key: str) -> dict[str, float]:
    pre = key + "."
    return {k[len(pre):]: v for k, v in theta.items() if k.startswith(pre)}


NOMINAL = Chamber
