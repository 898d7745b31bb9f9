"""The closed loop: plant + controller at 500 Hz with a zero-order-held command, and the 512 Hz logger.

Two ways in:

* ``run_closed_loop(duration_s, events, ...)`` runs everything in ONE compiled
  kernel and returns a ``LoopResult``: per-tick arrays (time, ADC codes, sensor
  volts, ``u_mV``, the controller's read-back slots, true plant signals) and the
  logger frame (the columns of ``recording-format.md``: true signals + sensor
  noise; ``LoopResult.recording()`` adds the DAQ's logger-only noise and 16-bit
  quantisation via ``ref.logger.apply_daq``).
* ``PlantSession`` steps the plant one tick at a time from Python for
  firmware-in-the-loop: ``s.sense()`` gives the three ADC codes (and volts) at
  the current tick, ``s.advance(u_mV)`` holds that command for one 2 ms tick.

Command path (CHOICE): with the float controller the command reaches the valve
unquantised (the ideal reference); a plug that models the firmware returns its
DAC code as ``code*5000/4096`` mV (``ref.sensors.dac_mV``).

Timing (CHOICE): tick ``k`` samples the sensors at ``t_k = k*Ts`` and its command
acts from ``t_k`` to ``t_{k+1}`` (the computation latency, tens of us on the MCU,
is neglected). Host commands and bench events at time ``t`` apply before the
first tick with ``t_k >= t``. The logger samples at ``t_log0 + j/512`` s, where
``t_log0 = logger_phase_s`` (the free-running DAQ's start), reading the same
sensor-noise processes as the ADCs (``ref.noise``).

Controller-plug contract (``controller=`` of ``run_closed_loop``): a
``ControllerPlug(tick, event, ist, fst, tables)`` where
  ``tick(ist: int64[:], fst: float64[:], tables: float64[:, :], adc0, adc1, adc2: int,
  volts0, volts1, volts2: float) -> float`` is an ``@njit`` function returning the
  valve command in mV (an integer controller returns ``dac_code*5000/4096``), and
  must write its read-back into ``fst[0:8]`` (integrator in mV, p_fluid, p_air,
  v, v_set, e, u_mV, mode; see ``ref.float_controller.R_*``; NaN where it has
  none); ``event(ist, fst, tables, kind, a, b, c)`` is an ``@njit`` function
  applying the host commands ``ref.host_commands.CMD_*`` (ignore unknown kinds);
  bench events (``EV_PUMP``, ``EV_ORIFICE``, ``EV_SUPPLY``) never reach the plug.
  ``ist``/``fst`` are the plug's own state arrays (mutated in place), ``tables``
  a float64 2-D array the plug may use for loaded curves (rows of V(P) values).
  ``controller="float"`` (default) is ``ref.float_controller`` (its kernel is cached
  on disk). Any other plug compiles the kernel once per process (numba specialises
  on the functions and cannot cache a kernel that takes them as arguments).

Never: re-implements the plant or the controller (``ref.plant``,
``ref.float_controller``), or writes files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import pandas as pd
from numba import njit

from ref import float_controller as fc
from ref.bench_params import BENCH, M_PER_IN, PA_PER_PSI, Bench
from ref.host_commands import (CMD_ENABLE, CMD_SET_LINEAR, CMD_SET_TABLE, CONTROLLER_KINDS, EV_ORIFICE,
                               EV_PUMP, EV_SUPPLY, KIND_NAMES)
from ref.noise import NOISE_GRID_HZ, SensorNoise, noise_at
from ref.plant import (L_P_AIR_mmHg, L_P_FLUID_mmHg, L_Q_IN_Lmin, L_U_mV, L_W_mm, N_LOG, N_WORK, NX, X_AUG_READY,
                       X_SPOOL_mV, X_W_mm, advance_tick, aug_needs_states, invalidate_derivative, measured_air_mmHg,
                       measured_fluid_mmHg, measured_w_mm, new_breaks, new_work, prime_aug_states,
                       volume_coordinate_mL)
from ref.plant_params import (A_SKEW_AIR_s, A_SKEW_DEFL_s, A_SKEW_FLUID_s, P_P_ATM_Pa, P_SUPPLY_Pa, P_ADC_CODES, P_ADC_VREF_V, P_RAIL_HI_V, P_RAIL_LO_V, P_SA_PHYS_LO,
                              P_SF_PHYS_LO, P_SW_PHYS_LO, P_TICK_s, check_aug, nominal_aug,
                              pack_plant, set_orifice_area)
from ref.pump import schedule_pump_change
from ref.sensors import adc_code, to_volts

DEFAULT_N_SUB = 1  # RK4 steps per 2 ms tick (plus the kink cuts); see tests/test_plant_convergence.py

# per-tick float columns
T_T_s = 0
T_V_FLUID = 1
T_V_AIR = 2
T_V_DEFL = 3
T_U_mV = 4
T_R0 = 5  # controller read-back slots 0..7 follow
T_P_FLUID_TRUE = 13
T_P_AIR_TRUE = 14
T_W_TRUE = 15
T_V_TRUE = 16
T_SLOPE = 17  # host settings in effect (what the logger records)
T_INTERCEPT = 18
T_ENABLED = 19
N_TICK_COLS = 20
# extra logger columns after the plant's N_LOG
LX_SLOPE = N_LOG
LX_INTERCEPT = N_LOG + 1
LX_ENABLED = N_LOG + 2
N_LOG_COLS = N_LOG + 3

TICK_COLUMN_NAMES = ["t_s", "volts_fluid", "volts_air", "volts_defl", "u_mV", "integ_mV", "ctl_p_fluid_mmHg",
                     "ctl_p_air_mmHg", "ctl_v_mL", "ctl_v_set_mL", "ctl_e_mL", "ctl_u_mV", "ctl_mode",
                     "p_fluid_true_mmHg", "p_air_true_mmHg", "w_true_mm", "v_true_mL", "slope_mL_per_mmHg",
                     "intercept_mL", "enabled"]
RECORDING_COLUMNS = ["t_s", "p_fluid_mmHg", "p_air_mmHg", "w_mm", "q_in_Lmin", "u_valve_mV",
                     "slope_mL_per_mmHg", "intercept_mL", "enabled"]


@dataclass
class ControllerPlug:
    """A numba controller for the loop (see the module docstring for the contract)."""

    tick: Callable
    event: Callable
    ist: np.ndarray
    fst: np.ndarray
    tables: np.ndarray = field(default_factory=lambda: np.zeros((1, 2)))


def float_plug(bench: Bench = BENCH, enabled: bool = True, slope_mL_per_mmHg: float = 0.0,
               intercept_mL: float = 100.0, tables: np.ndarray | None = None) -> ControllerPlug:
    ist, fst = fc.new_state(bench, enabled, slope_mL_per_mmHg, intercept_mL)
    t = np.zeros((1, 2)) if tables is None else np.ascontiguousarray(tables, dtype=np.float64)
    return ControllerPlug(fc.tick, fc.event, ist, fst, t)


def curve_table(curve, p_lo_mmHg: float = -40.0, p_hi_mmHg: float = 300.0, n: int = 3401) -> np.ndarray:
    """A dense V(P) row (0.1 mmHg spacing by default) from any object with ``.v_set_mL(p)``."""
    p = np.linspace(p_lo_mmHg, p_hi_mmHg, n)
    v = np.asarray(curve.v_set_mL(p), dtype=np.float64)
    if v.shape != p.shape or not np.all(np.isfinite(v)):
        raise ValueError("curve.v_set_mL must return one finite volume per pressure")
    return v


# ---- sensing (shared by the kernel and PlantSession) ----------------------------------
@njit(cache=True)
def sense(t_s: float, x: np.ndarray, prm: np.ndarray, aug: np.ndarray, grid: np.ndarray, grid_hz: float,
          volts: np.ndarray, codes: np.ndarray) -> None:
    """Sensor volts (noise included, rails applied) and 10-bit ADC codes at ``t_s``."""
    rl, rh = prm[P_RAIL_LO_V], prm[P_RAIL_HI_V]
    pf = measured_fluid_mmHg(t_s, x, prm, aug) + noise_at(grid, 0, t_s, grid_hz)
    pa = measured_air_mmHg(x, prm, aug) + noise_at(grid, 1, t_s, grid_hz)
    w = measured_w_mm(x, aug) + noise_at(grid, 2, t_s, grid_hz)
    volts[0] = to_volts(pf, prm[P_SF_PHYS_LO], prm[P_SF_PHYS_LO + 1], prm[P_SF_PHYS_LO + 2], rl, rh)
    volts[1] = to_volts(pa, prm[P_SA_PHYS_LO], prm[P_SA_PHYS_LO + 1], prm[P_SA_PHYS_LO + 2], rl, rh)
    volts[2] = to_volts(w, prm[P_SW_PHYS_LO], prm[P_SW_PHYS_LO + 1], prm[P_SW_PHYS_LO + 2], rl, rh)
    for i in range(3):
        codes[i] = adc_code(volts[i], prm[P_ADC_VREF_V], prm[P_ADC_CODES])


@njit(cache=True)
def apply_plant_event(t_s: float, kind: int, a: float, b: float, c: float, prm: np.ndarray) -> None:
    if kind == EV_PUMP:
        period = 60.0 / a
        schedule_pump_change(t_s, prm, period, b * period, c * 1e-6)
    elif kind == EV_ORIFICE:
        set_orifice_area(prm, a * M_PER_IN * M_PER_IN)
    elif kind == EV_SUPPLY:
        prm[P_SUPPLY_Pa] = prm[P_P_ATM_Pa] + a * PA_PER_PSI


@njit(cache=True)
def _host_setting(kind: int, a: float, b: float, c: float, tables: np.ndarray, host: np.ndarray) -> None:
    """What the logger records as the set point in effect (host side)."""
    if kind == CMD_SET_LINEAR:
        host[0] = a
        host[1] = b
    elif kind == CMD_SET_TABLE:
        # CHOICE: a loaded curve is logged as its secant slope over 50-250 mmHg and its value at 0 mmHg
        row = int(a)
        v50 = fc._table_lookup(tables, row, b, c, 50.0)
        v250 = fc._table_lookup(tables, row, b, c, 250.0)
        host[0] = (v250 - v50) / 200.0
        host[1] = fc._table_lookup(tables, row, b, c, 0.0)
    elif kind == CMD_ENABLE:
        host[2] = 1.0 if a != 0.0 else 0.0


@njit(cache=True)
def _loop_kernel_float(ist, fst, tables, prm, aug, x, k0, n_ticks, n_sub, events, ev_pos, grid, grid_hz, host, log_t,
                       log_pos, log_out, tick_out, tick_adc):
    """The loop with the float reference controller: no function arguments, so numba caches it
    across processes (a kernel that takes the controller as an argument recompiles per process)."""
    _loop_kernel(fc.tick, fc.event, ist, fst, tables, prm, aug, x, k0, n_ticks, n_sub, events, ev_pos, grid,
                 grid_hz, host, log_t, log_pos, log_out, tick_out, tick_adc)


@njit
def _loop_kernel(ctl_tick, ctl_event, ist, fst, tables, prm, aug, x, k0, n_ticks, n_sub, events, ev_pos, grid,
                 grid_hz, host, log_t, log_pos, log_out, tick_out, tick_adc):
    tick_s = prm[P_TICK_s]
    brk = np.zeros(64)
    work = np.zeros((N_WORK, NX))
    volts = np.zeros(3)
    codes = np.zeros(3, dtype=np.int64)
    n_ev = events.shape[0]
    if x[X_AUG_READY] == 0.0 and aug_needs_states(aug):  # family states start from the plant state
        prime_aug_states(k0 * tick_s, x, x[X_SPOOL_mV], prm, aug)
    for i in range(n_ticks):
        k = k0 + i
        t = k * tick_s
        while ev_pos[0] < n_ev and events[ev_pos[0], 0] <= t + 1e-12:
            kind = int(events[ev_pos[0], 1])
            a, b, c = events[ev_pos[0], 2], events[ev_pos[0], 3], events[ev_pos[0], 4]
            if kind == EV_PUMP or kind == EV_ORIFICE or kind == EV_SUPPLY:
                apply_plant_event(t, kind, a, b, c, prm)
                invalidate_derivative(work)
            else:
                ctl_event(ist, fst, tables, kind, a, b, c)
                _host_setting(kind, a, b, c, tables, host)
            ev_pos[0] += 1
        sense(t, x, prm, aug, grid, grid_hz, volts, codes)
        u = ctl_tick(ist, fst, tables, codes[0], codes[1], codes[2], volts[0], volts[1], volts[2])
        row = tick_out[i]
        row[T_T_s] = t
        row[T_V_FLUID] = volts[0]
        row[T_V_AIR] = volts[1]
        row[T_V_DEFL] = volts[2]
        row[T_U_mV] = u
        for j in range(8):
            row[T_R0 + j] = fst[j]
        row[T_P_FLUID_TRUE] = measured_fluid_mmHg(t, x, prm, aug)
        row[T_P_AIR_TRUE] = measured_air_mmHg(x, prm, aug)
        row[T_W_TRUE] = x[X_W_mm]
        row[T_V_TRUE] = volume_coordinate_mL(x[X_W_mm], prm)
        row[T_SLOPE] = host[0]
        row[T_INTERCEPT] = host[1]
        row[T_ENABLED] = host[2]
        for j in range(3):
            tick_adc[i, j] = codes[j]
        p_before = log_pos[0]
        advance_tick(t, tick_s, n_sub, x, u, prm, aug, work, brk, log_t, log_pos, log_out)
        for j in range(p_before, log_pos[0]):
            log_out[j, LX_SLOPE] = host[0]
            log_out[j, LX_INTERCEPT] = host[1]
            log_out[j, LX_ENABLED] = host[2]


def _resolve_plug(controller, bench: Bench, initial_curve: tuple[float, float], enabled: bool) -> ControllerPlug:
    if isinstance(controller, ControllerPlug):
        return controller
    if controller == "float":
        return float_plug(bench, enabled, initial_curve[0], initial_curve[1])
    raise ValueError(f"controller must be 'float' or a ControllerPlug, got {controller!r}")


CURVE_P_LO_mmHg = -40.0
CURVE_P_HI_mmHg = 300.0
CURVE_N = 3401  # dense table, 0.1 mmHg spacing


def expand_curve_events(events: Sequence[tuple], tables: np.ndarray | None) -> tuple[list[tuple], np.ndarray | None]:
    """Turn ``(t_s, CMD_SET_TABLE, curve)`` events whose third item is a curve object (anything with
    ``.v_set_mL(p)``, e.g. ``ref.setpoint_curves``) into table rows + plain ``CMD_SET_TABLE`` events."""
    rows = [] if tables is None else list(np.atleast_2d(np.asarray(tables, dtype=np.float64)))
    out = []
    for ev in events:
        if len(ev) >= 3 and ev[1] == CMD_SET_TABLE and hasattr(ev[2], "v_set_mL"):
            row = curve_table(ev[2], CURVE_P_LO_mmHg, CURVE_P_HI_mmHg, CURVE_N)
            if rows and len(rows[0]) != row.size:
                raise ValueError("curve objects and explicit tables of another length cannot be mixed")
            rows.append(row)
            out.append((ev[0], CMD_SET_TABLE, float(len(rows) - 1), CURVE_P_LO_mmHg, CURVE_P_HI_mmHg))
        else:
            out.append(tuple(ev))
    return out, (np.vstack(rows) if rows else None)


def _state(x0) -> np.ndarray:
    x = np.array(x0, dtype=np.float64)
    if x.shape != (NX,) or not np.all(np.isfinite(x)):
        raise ValueError(f"x0 must be {NX} finite floats (ref.plant state layout), got shape {x.shape}")
    return x


def events_array(events: Sequence[tuple]) -> np.ndarray:
    """Events as rows ``(t_s, kind, a, b, c)`` sorted by time (stable), float64."""
    rows = []
    for ev in events:
        t, kind, *args = ev
        args = list(args) + [0.0] * (3 - len(args))
        if kind not in KIND_NAMES:
            raise ValueError(f"unknown event kind {kind!r}")
        rows.append([float(t), float(kind)] + [float(v) for v in args[:3]])
    if not rows:
        return np.zeros((0, 5))
    arr = np.array(rows, dtype=np.float64)
    return arr[np.argsort(arr[:, 0], kind="stable")]


@dataclass
class LoopResult:
    """A closed-loop run: raw arrays from the kernel, DataFrames built on first access."""

    tick_out: np.ndarray  # (n_ticks, N_TICK_COLS), columns T_* / TICK_COLUMN_NAMES
    tick_adc: np.ndarray  # (n_ticks, 3) ADC codes fluid, air, deflection
    log_out: np.ndarray  # (n_log, N_LOG_COLS) plant signals at the logger instants (no noise)
    log_t: np.ndarray  # simulation times of the logger instants
    noise: SensorNoise
    x_final: np.ndarray
    t_start_s: float  # simulation time of the first recorded tick (after the settling pre-roll)
    bench: Bench
    seed: int
    sidecar_extra: dict = field(default_factory=dict)
    skew_s: tuple = (0.0, 0.0, 0.0)  # channel_skew of p_fluid, p_air, w (their samples are this much late)
    captured: np.ndarray = field(default_factory=lambda: np.zeros((0, NX)))  # states at ``capture_ticks``
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def ticks(self) -> pd.DataFrame:
        """One row per 500 Hz tick (TICK_COLUMN_NAMES + adc_fluid/adc_air/adc_defl), t from the recording start."""
        if "ticks" not in self._cache:
            df = pd.DataFrame(self.tick_out, columns=TICK_COLUMN_NAMES)
            df["t_s"] -= self.t_start_s
            for j, name in enumerate(("adc_fluid", "adc_air", "adc_defl")):
                df[name] = self.tick_adc[:, j]
            self._cache["ticks"] = df
        return self._cache["ticks"]

    @property
    def logger(self) -> pd.DataFrame:
        """The recording columns at the logger instants: true signals + sensor noise, before the DAQ."""
        if "logger" not in self._cache:
            self._cache["logger"] = _logger_frame(self.log_out, self.log_t, self.noise, self.bench, self.skew_s)
        return self._cache["logger"]

    @property
    def logger_truth(self) -> pd.DataFrame:
        """The same instants without noise, plus true volume, outflow and spool position."""
        from ref.plant import L_Q_OUT_Lmin, L_SPOOL_mV, L_V_mL

        lo = self.log_out
        return pd.DataFrame({"t_s": np.arange(lo.shape[0]) / self.bench.logger.sample_rate_Hz,
                             "p_fluid_mmHg": lo[:, L_P_FLUID_mmHg], "p_air_mmHg": lo[:, L_P_AIR_mmHg],
                             "w_mm": lo[:, L_W_mm], "q_in_Lmin": lo[:, L_Q_IN_Lmin], "u_valve_mV": lo[:, L_U_mV],
                             "v_true_mL": lo[:, L_V_mL], "q_out_Lmin": lo[:, L_Q_OUT_Lmin],
                             "spool_mV": lo[:, L_SPOOL_mV], "t_sim_s": self.log_t})

    def recording(self, add_noise: bool = True) -> pd.DataFrame:
        """What the host logger writes: ``ref.logger.apply_daq`` on the logger frame."""
        from ref.logger import apply_daq

        return apply_daq(self.logger, self.bench, seed=self.seed, add_noise=add_noise)


def skew_s(aug: np.ndarray) -> tuple[float, float, float]:
    """channel_skew's per-channel sampling offsets (p_fluid, p_air, w), seconds."""
    return float(aug[A_SKEW_FLUID_s]), float(aug[A_SKEW_AIR_s]), float(aug[A_SKEW_DEFL_s])


def _skewed_instants(log_t: np.ndarray, skew: Sequence[float], t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """All sampling instants (the logger's, then each skewed channel's ``t + s``) sorted, and the sort order.

    CHOICE: an instant past the run's end (the last sample with a positive skew) is clipped into the
    last step, one before 0 is sampled at the start: only the edge sample is affected.
    """
    blocks = [log_t] + [np.clip(log_t + s, 0.0, t_end - 1e-9) for s in skew if s != 0.0]
    all_t = np.concatenate(blocks)
    order = np.argsort(all_t, kind="stable")
    return np.ascontiguousarray(all_t[order]), order


def _unskew(log_sorted: np.ndarray, order: np.ndarray, n_log: int, skew: Sequence[float]) -> np.ndarray:
    """The logger rows with each skewed channel's column taken from its own instants."""
    allrows = np.empty_like(log_sorted)
    allrows[order] = log_sorted
    out = allrows[:n_log].copy()
    b = 1
    for s, col in zip(skew, (L_P_FLUID_mmHg, L_P_AIR_mmHg, L_W_mm)):
        if s != 0.0:
            out[:, col] = allrows[b * n_log:(b + 1) * n_log, col]
            b += 1
    return out


def _logger_frame(log_out: np.ndarray, log_t: np.ndarray, noise: SensorNoise, bench: Bench,
                  skew: Sequence[float] = (0.0, 0.0, 0.0)) -> pd.DataFrame:
    n = log_out.shape[0]
    nz = noise.at(log_t) if n else np.zeros((3, 0))
    if n and any(s != 0.0 for s in skew):  # a skewed channel reads its sensor noise at its own instants
        nz = nz.copy()
        for c, s in enumerate(skew):
            if s != 0.0:
                nz[c] = noise.at(log_t + s)[c]
    return pd.DataFrame({
        "t_s": np.arange(n) / bench.logger.sample_rate_Hz,
        "p_fluid_mmHg": log_out[:, L_P_FLUID_mmHg] + nz[0],
        "p_air_mmHg": log_out[:, L_P_AIR_mmHg] + nz[1],
        "w_mm": log_out[:, L_W_mm] + nz[2],
        "q_in_Lmin": log_out[:, L_Q_IN_Lmin],
        "u_valve_mV": log_out[:, L_U_mV],
        "slope_mL_per_mmHg": log_out[:, LX_SLOPE],
        "intercept_mL": log_out[:, LX_INTERCEPT],
        "enabled": log_out[:, LX_ENABLED].astype(np.int64),
    }, columns=RECORDING_COLUMNS)


def settled_state(slope_mL_per_mmHg: float, intercept_mL: float, bench: Bench = BENCH,
                  prm: np.ndarray | None = None) -> np.ndarray:
    """A plant state on the set-point curve at the steady orifice pressure of the mean pump flow.

    CHOICE: ``P = rho/(2 A^2) Qmean^2`` (the steady pressure that passes the pump's mean
    flow), ``V = clamp(intercept + slope*P, 50, 300)``, the air pressure from the force
    balance, spool at the valve centre. A pre-roll of whole beats then settles the loop.
    """
    from ref.membrane import deflection_from_volume_mm

    prm = pack_plant(bench) if prm is None else prm
    lp = bench.loop
    q_mean = lp.stroke_volume_mL * 1e-6 / lp.beat_period_s
    p_Pa = lp.fluid_density_kg_m3 / (2.0 * lp.orifice_area_m2 ** 2) * q_mean ** 2
    p_mmHg = p_Pa / 133.322387415
    v = min(bench.controller.v_set_max_mL, max(bench.controller.v_set_min_mL, intercept_mL + slope_mL_per_mmHg * p_mmHg))
    w = float(deflection_from_volume_mm(v, bench.membrane))
    from ref.plant import elastic_pressure_Pa, initial_state

    p_el = elastic_pressure_Pa(w, prm, nominal_aug())
    return initial_state(w, (p_Pa - p_el) / 133.322387415, bench.controller.valve_centre_mV, prm)


def run_closed_loop(duration_s: float, events: Sequence[tuple] = (), *, bench: Bench = BENCH, seed: int = 0,
                    controller="float", initial_curve: tuple[float, float] = (0.8, 100.0), enabled: bool = True,
                    x0: np.ndarray | None = None, settle_s: float = 0.0, logger_phase_s: float = 0.37e-3,
                    n_sub: int = DEFAULT_N_SUB, aug: np.ndarray | None = None, noise: bool = True,
                    tables: np.ndarray | None = None, capture_ticks: Sequence[int] = ()) -> LoopResult:
    """Run plant + controller for ``settle_s`` (not recorded) then ``duration_s`` (recorded).

    ``events``: tuples ``(t_s, kind, a, b, c)`` with ``t_s`` from the start of the recording
    and ``kind`` from ``ref.host_commands``. ``initial_curve``/``enabled``: the controller's
    state at the start. ``x0``: initial plant state (default ``settled_state`` of the
    initial curve). ``tables``: dense V(P) rows for ``CMD_SET_TABLE`` (float controller); an
    event ``(t_s, CMD_SET_TABLE, curve)`` with a curve object (``.v_set_mL``) adds its own row.
    ``capture_ticks``: recorded ticks (0 = the first) at whose start the plant state is kept
    (``LoopResult.captured``, one row each, in the order given): the kernel is run in pieces
    between them, its state carried in place.
    """
    if duration_s <= 0 or settle_s < 0:
        raise ValueError("duration_s must be > 0 and settle_s >= 0")
    prm = pack_plant(bench)
    aug = nominal_aug() if aug is None else check_aug(aug)
    tick_s = bench.controller.ts_s
    plug = _resolve_plug(controller, bench, initial_curve, enabled)
    events, tables = expand_curve_events(events, tables)
    if tables is not None:
        plug.tables = np.ascontiguousarray(tables, dtype=np.float64)
    x = settled_state(initial_curve[0], initial_curve[1], bench, prm) if x0 is None else _state(x0)
    n_settle = int(round(settle_s / tick_s))
    n_rec = int(round(duration_s / tick_s))
    n_ticks = n_settle + n_rec
    t_start = n_settle * tick_s
    t_end = n_ticks * tick_s
    ev = events_array(events)
    ev[:, 0] += t_start
    sn = SensorNoise(seed, bench, t_end + 0.01, enabled=noise)
    fs_log = bench.logger.sample_rate_Hz
    t_log0 = t_start + logger_phase_s
    n_log = max(0, int(math.floor((t_end - t_log0) * fs_log - 1e-9)) + 1)
    log_t = t_log0 + np.arange(n_log) / fs_log
    skew = skew_s(aug)
    log_t_run = log_t
    if any(s != 0.0 for s in skew):  # channel_skew: the skewed channels get their own sampling instants
        log_t_run, order = _skewed_instants(log_t, skew, t_end)
    log_out = np.zeros((log_t_run.size, N_LOG_COLS))
    tick_out = np.zeros((n_ticks, N_TICK_COLS))
    tick_adc = np.zeros((n_ticks, 3), dtype=np.int64)
    host = np.array([initial_curve[0], initial_curve[1], 1.0 if enabled else 0.0])
    ev_pos, log_pos = np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64)
    cuts = sorted({n_settle + int(k) for k in capture_ticks})
    if cuts and not (n_settle <= cuts[0] and cuts[-1] < n_ticks):
        raise ValueError(f"capture_ticks must lie in 0..{n_rec - 1}, got {min(capture_ticks)}..{max(capture_ticks)}")
    kept = {}
    for a, b in zip([0] + cuts, cuts + [n_ticks]):
        if b > a:
            args = (plug.ist, plug.fst, plug.tables, prm, aug, x, a, b - a, n_sub, ev, ev_pos, sn.grid,
                    NOISE_GRID_HZ, host, log_t_run, log_pos, log_out, tick_out[a:b], tick_adc[a:b])
            if plug.tick is fc.tick and plug.event is fc.event:
                _loop_kernel_float(*args)
            else:
                _loop_kernel(plug.tick, plug.event, *args)
        if b < n_ticks:
            kept[b] = x.copy()
    if log_t_run is not log_t:
        log_out = _unskew(log_out, order, n_log, skew)
    return LoopResult(tick_out=tick_out[n_settle:], tick_adc=tick_adc[n_settle:], log_out=log_out, log_t=log_t,
                      noise=sn, x_final=x, t_start_s=t_start, bench=bench, seed=seed,
                      sidecar_extra={"logger_phase_s": logger_phase_s, "n_sub": n_sub, "settle_s": t_start},
                      skew_s=skew,
                      captured=np.array([kept[n_settle + int(k)] for k in capture_ticks]).reshape(-1, NX))


class PlantSession:
    """The plant stepped one tick at a time from Python (firmware-in-the-loop).

    >>> s = PlantSession(BENCH, seed=1)
    >>> adc = s.sense()            # (adc_fluid, adc_air, adc_defl) at the current tick
    >>> s.advance(u_mV)            # hold u for one 2 ms tick; logger samples inside are kept
    ``s.volts`` holds the three sensor voltages of the last ``sense``; ``s.event(kind, a, b, c)``
    applies a bench event (``EV_PUMP``/``EV_ORIFICE``/``EV_SUPPLY``) now; ``s.set_logged_setpoint(...)``
    tells the logger what the host has set; ``s.logger_frame()`` returns the recording columns.
    """

    def __init__(self, bench: Bench = BENCH, seed: int = 0, x0: np.ndarray | None = None,
                 initial_curve: tuple[float, float] = (0.8, 100.0), enabled: bool = True,
                 logger_phase_s: float = 0.37e-3, n_sub: int = DEFAULT_N_SUB, aug: np.ndarray | None = None,
                 noise: bool = True) -> None:
        self.bench = bench
        self.seed = seed
        self.prm = pack_plant(bench)
        self.aug = nominal_aug() if aug is None else check_aug(aug)
        if any(s != 0.0 for s in skew_s(self.aug)):
            raise NotImplementedError("channel_skew (A_SKEW_* slots) is applied by run_closed_loop's logger, "
                                      "not by PlantSession")
        self.x = settled_state(initial_curve[0], initial_curve[1], bench, self.prm) if x0 is None \
            else _state(x0)
        prime_aug_states(0.0, self.x, float(self.x[X_SPOOL_mV]), self.prm, self.aug)
        self.n_sub = n_sub
        self.tick_s = bench.controller.ts_s
        self.k = 0
        self._noise = SensorNoise(seed, bench, 1.0, enabled=noise)
        self._brk = new_breaks()
        self._work = new_work()
        self.volts = np.zeros(3)
        self.codes = np.zeros(3, dtype=np.int64)
        self._sensed_k = -1
        self._host = np.array([initial_curve[0], initial_curve[1], 1.0 if enabled else 0.0])
        self._log_phase = logger_phase_s
        self._log_rows: list[np.ndarray] = []
        self._log_t = np.zeros(0)
        self._log_out = np.zeros((0, N_LOG_COLS))
        self._log_pos = np.zeros(1, dtype=np.int64)
        self._log_base = 0

    @property
    def t_s(self) -> float:
        return self.k * self.tick_s

    def sense(self) -> tuple[int, int, int]:
        """ADC codes (fluid, air, deflection) at the current tick (sensor noise included)."""
        t = self.t_s
        grid = self._noise.ensure(t + 1.0)
        sense(t, self.x, self.prm, self.aug, grid, NOISE_GRID_HZ, self.volts, self.codes)
        self._sensed_k = self.k
        return int(self.codes[0]), int(self.codes[1]), int(self.codes[2])

    def event(self, kind: int, a: float, b: float = 0.0, c: float = 0.0) -> None:
        if kind in CONTROLLER_KINDS:
            raise ValueError("host commands go to the controller; use set_logged_setpoint for the logger")
        apply_plant_event(self.t_s, int(kind), float(a), float(b), float(c), self.prm)
        invalidate_derivative(self._work)

    def set_logged_setpoint(self, slope_mL_per_mmHg: float, intercept_mL: float, enabled: bool) -> None:
        self._host[:] = (slope_mL_per_mmHg, intercept_mL, 1.0 if enabled else 0.0)

    def _ensure_log(self) -> None:
        fs = self.bench.logger.sample_rate_Hz
        t_next = self.t_s + self.tick_s
        n_have = self._log_base + self._log_t.shape[0]
        n_need = int(math.floor((t_next - self._log_phase) * fs)) + 2
        if n_need > n_have:
            self._flush_log()
            m = max(n_need - self._log_base, 1024)
            self._log_t = self._log_phase + (self._log_base + np.arange(m)) / fs
            self._log_out = np.zeros((m, N_LOG_COLS))
            self._log_pos[0] = 0

    def _flush_log(self) -> None:
        n = int(self._log_pos[0])
        if n:
            self._log_rows.append(self._log_out[:n].copy())
            self._log_base += n
        self._log_t = np.zeros(0)
        self._log_out = np.zeros((0, N_LOG_COLS))
        self._log_pos[0] = 0

    def advance(self, u_mV: float) -> None:
        """Hold ``u_mV`` for one tick and advance the plant to the next tick."""
        self._ensure_log()
        p0 = int(self._log_pos[0])
        advance_tick(self.t_s, self.tick_s, self.n_sub, self.x, float(u_mV), self.prm, self.aug, self._work,
                     self._brk, self._log_t, self._log_pos, self._log_out)
        p1 = int(self._log_pos[0])
        self._log_out[p0:p1, LX_SLOPE] = self._host[0]
        self._log_out[p0:p1, LX_INTERCEPT] = self._host[1]
        self._log_out[p0:p1, LX_ENABLED] = self._host[2]
        self.k += 1

    def truth(self) -> dict[str, float]:
        return {"w_mm": float(self.x[X_W_mm]), "p_air_mmHg": float(measured_air_mmHg(self.x, self.prm, self.aug)),
                "p_fluid_mmHg": float(measured_fluid_mmHg(self.t_s, self.x, self.prm, self.aug)),
                "v_mL": float(volume_coordinate_mL(self.x[X_W_mm], self.prm))}

    def logger_frame(self) -> pd.DataFrame:
        """The logger samples so far, in the recording columns (true + sensor noise, before the DAQ)."""
        n = int(self._log_pos[0])
        rows = self._log_rows + ([self._log_out[:n]] if n else [])
        out = np.vstack(rows) if rows else np.zeros((0, N_LOG_COLS))
        t_sim = self._log_phase + np.arange(out.shape[0]) / self.bench.logger.sample_rate_Hz
        return _logger_frame(out, t_sim, self._noise, self.bench)
