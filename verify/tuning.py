"""Controller design on the model: tune Kp and Ki for volume tracking under the firmware's constraints.

Holds the pieces ``compliance tune`` and the update-rate study compose:

* ``Gains``: a PI in the firmware's formats (Kp in Q8.7 DAC codes per mL, Ki*Ts in Q0.15
  DAC codes per mL per tick, ``ref.datapath_constants``); ``Gains.design`` rounds physical
  gains to those grids (or refuses them when they do not fit int16), ``exact=True`` keeps
  the float values (the update-rate study's float controller).
* ``OperatingPoint`` and ``design_grid``: the operating range (slopes 0.6-2.4 mL/mmHg,
  rates 40-120 bpm, strokes 40-100 mL; corners + centre).
* ``simulate_step``: the nominal closed loop (``ref.closed_loop`` with the float controller
  ``ref.float_controller`` carrying the gains) through a set-point change at a beat start;
  tracking error rms/max and per-beat systolic/diastolic regression slopes from the 512 Hz
  true signals; settling in beats.
* ``linearise`` / ``loop_margins``: the plant linearised numerically (finite-difference
  Jacobian of ``ref.plant.rhs``) at the settled state with the pump at its mean flow, the
  valve just outside its dead band on the filling and on the venting side, the spool lag,
  ZOH-discretised at Ts; gain and phase margins of ``L = -C(z) G(z)`` and the closed loop's
  spectral radius.
* ``tune``: the search, the paper's gains beside the tuned ones, robustness over the bench's
  *(estimate)* parameters, ``tune.json`` and figures.

Never: re-implements the plant or the controller (``ref``), or writes anything but through
``ref.atomic``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Sequence

import numpy as np

from ref.bench_params import BENCH, PA_PER_MMHG, Bench
from ref.datapath_constants import KI_FRAC_BITS, KP_FRAC_BITS
from ref.errors import KitError

PAPER_KP_mV_per_mL = BENCH.controller.kp_mV_per_mL  # -200.5
PAPER_KI_mV_per_mL_s = BENCH.controller.ki_mV_per_mL_s  # -24.8
# CHOICE: design targets. The mean fluid pressure is held at this value at every operating
# point by opening the orifice with the mean flow (a bench operator would do the same: 120 bpm
# x 100 mL through the nominal 0.0228 in^2 would need ~700 mmHg), and the curve's intercept
# puts the mean volume at the middle of the 50-300 mL region (intercept kept in 0..300 mL).
DESIGN_P_MEAN_mmHg = 70.0
DESIGN_V_MID_mL = 175.0
SLOPE_STEP_mL_per_mmHg = 0.4  # the paper's staircase step
SETTLE_TOL_REL = 0.10  # a beat's systolic and diastolic slopes within 10 % of the set point = settled
# CHOICE: the classic minimum margins, on the linearised loop at every operating point, on the
# valve's stronger (filling) side as well as the venting side. Tracking improves monotonically
# with |Kp| on this plant, so the tuned Kp lands on this constraint: it is the design knob.
MIN_GM_dB = 6.0
MIN_PM_deg = 30.0
SLOPE_COST_mL = 20.0  # cost weight of the relative slope error (see Evaluation.cost)


# ---- gains in the firmware's formats ------------------------------------------------------
def _dac_codes_per_mV(bench: Bench = BENCH) -> float:
    return bench.converters.dac_codes / bench.converters.dac_full_scale_mV


@dataclass(frozen=True)
class Gains:
    """A PI: Kp (mV/mL), Ki (mV/(mL s)), Ts (s); ``kp_q8_7``/``ki_q0_15`` the firmware integers (None if exact)."""

    kp_mV_per_mL: float
    ki_mV_per_mL_s: float
    ts_s: float
    kp_q8_7: int | None = None
    ki_q0_15: int | None = None

    @staticmethod
    def design(kp_mV_per_mL: float, ki_mV_per_mL_s: float, ts_s: float | None = None, *, exact: bool = False,
               bench: Bench = BENCH) -> "Gains":
        """Gains as the firmware can hold them: rounded to Q8.7 / Q0.15 (nearest), refused if not int16."""
        ts = bench.controller.ts_s if ts_s is None else float(ts_s)
        if not (math.isfinite(kp_mV_per_mL) and math.isfinite(ki_mV_per_mL_s)) or ts <= 0:
            raise KitError("gains must be finite and Ts > 0", field="gains", value=(kp_mV_per_mL, ki_mV_per_mL_s, ts))
        if exact:
            return Gains(float(kp_mV_per_mL), float(ki_mV_per_mL_s), ts)
        c = _dac_codes_per_mV(bench)
        kq = int(round(kp_mV_per_mL * c * (1 << KP_FRAC_BITS)))
        iq = int(round(ki_mV_per_mL_s * ts * c * (1 << KI_FRAC_BITS)))
        for name, q, v in (("Kp (Q8.7 DAC codes/mL)", kq, kp_mV_per_mL), ("Ki*Ts (Q0.15 DAC codes/(mL tick))", iq,
                                                                           ki_mV_per_mL_s)):
            if not -(1 << 15) <= q <= (1 << 15) - 1:
                raise KitError(f"{name} does not fit int16", field="gains", value=v)
        return Gains(kq / (1 << KP_FRAC_BITS) / c, iq / (1 << KI_FRAC_BITS) / c / ts, ts, kq, iq)

    @property
    def ki_ts_mV_per_mL(self) -> float:
        return self.ki_mV_per_mL_s * self.ts_s

    def as_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items()}


def gain_limits(ts_s: float | None = None, bench: Bench = BENCH) -> dict[str, float]:
    """The largest |Kp| (mV/mL) and |Ki| (mV/(mL s)) the formats hold, and their resolution."""
    ts = bench.controller.ts_s if ts_s is None else ts_s
    c = _dac_codes_per_mV(bench)
    return {"kp_max_mV_per_mL": (1 << 15) / (1 << KP_FRAC_BITS) / c,
            "kp_lsb_mV_per_mL": 1 / (1 << KP_FRAC_BITS) / c,
            "ki_max_mV_per_mL_s": (1 << 15) / (1 << KI_FRAC_BITS) / c / ts,
            "ki_lsb_mV_per_mL_s": 1 / (1 << KI_FRAC_BITS) / c / ts}


def controller_bench(g: Gains, bench: Bench = BENCH) -> Bench:
    """The bench the float controller reads its gains and tick from."""
    return replace(bench, controller=replace(bench.controller, kp_mV_per_mL=g.kp_mV_per_mL,
                                             ki_mV_per_mL_s=g.ki_mV_per_mL_s, tick_Hz=1.0 / g.ts_s))


# ---- operating points -----------------------------------------------------------------------
@dataclass(frozen=True)
class OperatingPoint:
    slope: float  # mL/mmHg, the set point after the change
    rate_bpm: float
    stroke_mL: float
    name: str = ""
    intercept_override_mL: float | None = None  # default: the design rule (DESIGN_V_MID_mL)
    orifice_override_in2: float | None = None  # default: the design rule (DESIGN_P_MEAN_mmHg)

    @property
    def beat_s(self) -> float:
        return 60.0 / self.rate_bpm

    @property
    def prev_slope(self) -> float:
        """The set point before the change: one staircase step below (above, for the small slopes)."""
        s = self.slope - SLOPE_STEP_mL_per_mmHg
        return s if s >= 0.2 else self.slope + SLOPE_STEP_mL_per_mmHg

    @property
    def intercept_mL(self) -> float:
        if self.intercept_override_mL is not None:
            return float(self.intercept_override_mL)
        return float(min(300.0, max(0.0, DESIGN_V_MID_mL - self.slope * DESIGN_P_MEAN_mmHg)))

    def orifice_in2(self, bench: Bench = BENCH) -> float:
        """The orifice area that passes the mean flow at DESIGN_P_MEAN_mmHg (the nominal flow law)."""
        from ref.bench_params import M_PER_IN

        if self.orifice_override_in2 is not None:
            return float(self.orifice_override_in2)
        q = self.stroke_mL * 1e-6 / self.beat_s
        a_m2 = q * math.sqrt(bench.loop.fluid_density_kg_m3 / (2.0 * DESIGN_P_MEAN_mmHg * PA_PER_MMHG))
        return a_m2 / M_PER_IN**2

    def label(self) -> str:
        return self.name or f"{self.slope:g} mL/mmHg, {self.rate_bpm:g} bpm, {self.stroke_mL:g} mL"


# The paper's experiment (bench.md): 1.2 -> 1.6 mL/mmHg, 100 mL intercept, 50 bpm, 80 mL, nominal orifice.
PAPER_POINT = OperatingPoint(1.6, BENCH.loop.pump_rate_bpm, BENCH.loop.stroke_volume_mL,
                             "paper: 1.2 -> 1.6 mL/mmHg, 50 bpm, 80 mL", 100.0, BENCH.loop.orifice_area_in2)


def design_grid(quick: bool = False) -> list[OperatingPoint]:
    """Corners + centre of slopes 0.6-2.4 mL/mmHg x rates 40-120 bpm x strokes 40-100 mL (quick: 2 corners + centre)."""
    centre = OperatingPoint(1.5, 80.0, 70.0, "centre")
    corners = [OperatingPoint(s, r, v) for s in (0.6, 2.4) for r in (40.0, 120.0) for v in (40.0, 100.0)]
    if quick:
        return [centre, OperatingPoint(0.6, 40.0, 100.0), OperatingPoint(2.4, 120.0, 100.0)]
    return [centre] + corners


def plant_bench(op: OperatingPoint, bench: Bench = BENCH, ts_s: float | None = None) -> Bench:
    b = bench.with_loop(pump_rate_bpm=op.rate_bpm, stroke_volume_mL=op.stroke_mL, orifice_area_in2=op.orifice_in2(bench))
    if ts_s is not None:
        b = replace(b, controller=replace(b.controller, tick_Hz=1.0 / ts_s))
    return b


# ---- the closed loop through a set-point change -------------------------------------------------
@dataclass
class StepResult:
    op: OperatingPoint
    rms_e_mL: float  # after the transition beat
    max_e_mL: float
    transition_max_e_mL: float  # in the transition beat
    settling_beats: int  # beats after the change before every later beat's slopes are within tolerance
    settled: bool
    slope_sys: list[float]  # per beat after the change
    slope_dia: list[float]
    slope_err_rel: float  # worst relative slope error over the beats after the transition beat
    u_jitter_mV: float  # rms of the valve command's tick-to-tick change (valve activity)
    diverged: bool
    trace: dict | None = None

    def summary(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k not in ("op", "trace")}
        d["op"] = self.op.label()
        return d


def _beat_slopes(t: np.ndarray, p: np.ndarray, v: np.ndarray, t0: float, beat: float, systole: float,
                 n: int) -> tuple[list[float], list[float]]:
    sys_s, dia_s = [], []
    for j in range(n):
        a = t0 + j * beat
        ph = t - a
        for out, sel in ((sys_s, (ph >= 0) & (ph < systole)), (dia_s, (ph >= systole) & (ph < beat))):
            pp, vv = p[sel], v[sel]
            out.append(float(np.polyfit(pp, vv, 1)[0]) if pp.size >= 4 and np.ptp(pp) > 1e-6 else math.nan)
    return sys_s, dia_s


def simulate_step(op: OperatingPoint, g: Gains, *, bench: Bench = BENCH, plant: Bench | None = None, seed: int = 0,
                  beats_before: int = 3, beats_after: int = 6, noise: bool = True, keep_trace: bool = False,
                  controller: str = "float") -> StepResult:
    """Settle on the previous curve, change to ``op.slope`` at a beat start, run ``beats_after`` beats.

    ``bench`` is what the controller knows (nominal); ``plant`` the plant's bench (default:
    ``bench`` at the operating point; a perturbed one for robustness). ``controller``: ``"float"``
    (the float reference carrying the gains) or ``"bit_exact"`` (the numba model of the firmware
    with the gains' Q8.7/Q0.15 integers in its constants; 500 Hz only). Metrics come from the
    plant's true 512 Hz signals, so they do not depend on the controller's rate.
    """
    from ref.closed_loop import float_plug, run_closed_loop
    from ref.host_commands import CMD_SET_LINEAR

    pb = plant_bench(op, bench, g.ts_s) if plant is None else replace(
        plant, controller=replace(plant.controller, tick_Hz=1.0 / g.ts_s))
    cb = controller_bench(g, bench)
    beat = op.beat_s
    plug = float_plug(cb, True, op.prev_slope, op.intercept_mL) if controller == "float" else \
        bit_exact_plug(g, op.prev_slope, op.intercept_mL, bench)
    n_sub = max(1, int(math.ceil(g.ts_s / 2e-3 - 1e-9)))  # RK4 steps of at most 2 ms, as the plant's default
    r = run_closed_loop((1 + beats_after) * beat, [(beat, CMD_SET_LINEAR, op.slope, op.intercept_mL)], bench=pb,
                        seed=seed, controller=plug, initial_curve=(op.prev_slope, op.intercept_mL),
                        settle_s=(beats_before - 1) * beat, n_sub=n_sub, noise=noise)
    lt = r.logger_truth
    t = lt["t_s"].to_numpy()
    p = lt["p_fluid_mmHg"].to_numpy()
    v = lt["v_true_mL"].to_numpy()
    ctl = bench.controller
    v_set = np.clip(op.intercept_mL + op.slope * p, ctl.v_set_min_mL, ctl.v_set_max_mL)
    e = v_set - v
    diverged = not np.all(np.isfinite(e))
    t_change = beat
    trans = (t >= t_change) & (t < t_change + beat)
    after = t >= t_change + beat
    e_after = e[after]
    systole = pb.loop.systole_s
    ss, sd = _beat_slopes(t, p, v, t_change, beat, systole, beats_after)
    ok = [abs(a - op.slope) <= SETTLE_TOL_REL * op.slope and abs(b - op.slope) <= SETTLE_TOL_REL * op.slope
          for a, b in zip(ss, sd)]
    settle = beats_after
    for j in range(beats_after - 1, -1, -1):
        if not ok[j]:
            break
        settle = j
    errs = [max(abs(a - op.slope), abs(b - op.slope)) / op.slope for a, b in zip(ss[1:], sd[1:])]
    u = r.ticks["u_mV"].to_numpy()
    res = StepResult(op=op, rms_e_mL=float(np.sqrt(np.mean(e_after**2))) if not diverged else math.inf,
                     max_e_mL=float(np.max(np.abs(e_after))) if not diverged else math.inf,
                     transition_max_e_mL=float(np.max(np.abs(e[trans]))) if not diverged else math.inf,
                     settling_beats=int(settle), settled=bool(settle < beats_after), slope_sys=ss, slope_dia=sd,
                     slope_err_rel=float(np.nanmax(errs)) if errs and not np.all(np.isnan(errs)) else math.inf,
                     u_jitter_mV=float(np.sqrt(np.mean(np.diff(u) ** 2))), diverged=diverged)
    if keep_trace:  # the set point in effect: the previous curve before the change
        v_eff = np.where(t < t_change, np.clip(op.intercept_mL + op.prev_slope * p, ctl.v_set_min_mL,
                                               ctl.v_set_max_mL), v_set)
        res.trace = {"t_s": t, "p_mmHg": p, "v_mL": v, "v_set_mL": v_eff, "t_ticks_s": r.ticks["t_s"].to_numpy(),
                     "u_mV": u}
    return res


def bit_exact_plug(g: Gains, slope_mL_per_mmHg: float, intercept_mL: float, bench: Bench = BENCH):
    """The firmware's integer model as a closed-loop plug, with ``g``'s integers as CK_KP_Q8_7 / CK_KI_Q0_15."""
    from ref import host_commands as hc
    from ref.closed_loop import ControllerPlug
    from ref.int_model import K_KI, K_KP, make_plug_state, plug_event, plug_tick
    from verify.model_runtime import model_constants

    if g.kp_q8_7 is None or abs(g.ts_s - bench.controller.ts_s) > 1e-12:
        raise ValueError("the bit-exact model needs Q-format gains at the firmware's own tick")
    k = model_constants().copy()
    k[K_KP] = g.kp_q8_7
    k[K_KI] = g.ki_q0_15
    ist, fst = make_plug_state(k, True, int(round(slope_mL_per_mmHg * 4096)), int(round(intercept_mL * 64)),
                               bench.converters.dac_mV_per_code,
                               (hc.CMD_SET_LINEAR, hc.CMD_SET_TABLE, hc.CMD_ENABLE, hc.CMD_SET_INTEGRATOR), 1.0 / 64)
    return ControllerPlug(plug_tick, plug_event, ist, fst)


# ---- linearisation and margins ------------------------------------------------------------------
@dataclass
class LinearPlant:
    """``dx/dt = A x + B s``, ``ds/dt = (u - s)/tau`` (spool), ``e = C x`` (x = [w mm, Pa Pa])."""

    A: np.ndarray
    B_fill: np.ndarray
    B_vent: np.ndarray
    C_e: np.ndarray
    tau_s: float
    point: dict = field(default_factory=dict)

    def state_space(self, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        b = self.B_fill if side == "fill" else self.B_vent
        a = np.zeros((3, 3))
        a[:2, :2] = self.A
        a[:2, 2] = b
        a[2, 2] = -1.0 / self.tau_s
        bb = np.array([0.0, 0.0, 1.0 / self.tau_s])
        return a, bb, np.array([self.C_e[0], self.C_e[1], 0.0])


def linearise(op: OperatingPoint, bench: Bench = BENCH, plant: Bench | None = None) -> LinearPlant:
    """Finite-difference linearisation of the nominal plant at the settled state with the pump at mean flow.

    CHOICE: the valve's small-signal gain is taken just outside its dead band (filling side and
    venting side separately). Inside the band the gain is zero; the dead band's describing
    function is real and lies in [0, 1], so these are the largest loop gains the band allows
    and the gain margins computed with them are the conservative ones.
    """
    from scipy.optimize import brentq

    from ref.membrane import deflection_from_volume_mm
    from ref.plant import (X_PA_Pa, X_W_mm, elastic_pressure_Pa, initial_state, orifice_flow_m3s, rhs,
                           volume_coordinate_mL)
    from ref.plant_params import nominal_aug, pack_plant

    pb = plant_bench(op, bench) if plant is None else plant
    prm = pack_plant(pb)
    aug = nominal_aug()
    q_mean = op.stroke_mL * 1e-6 / op.beat_s
    p_res = pb.loop.p_reservoir_mmHg * PA_PER_MMHG
    dp = brentq(lambda d: orifice_flow_m3s(d, prm, aug) - q_mean, 0.0, 1e7, xtol=1e-9)
    p_f = p_res + dp
    ctl = bench.controller
    v_raw = op.intercept_mL + op.slope * p_f / PA_PER_MMHG
    slope_eff = op.slope if ctl.v_set_min_mL < v_raw < ctl.v_set_max_mL else 0.0
    v_star = min(ctl.v_set_max_mL, max(ctl.v_set_min_mL, v_raw))
    w = float(deflection_from_volume_mm(v_star, pb.membrane))
    x0 = initial_state(w, (p_f - elastic_pressure_Pa(w, prm, aug)) / PA_PER_MMHG, ctl.valve_centre_mV, prm)
    dx = np.zeros_like(x0)

    def f(x: np.ndarray, spool: float) -> np.ndarray:
        rhs(0.0, x, spool, q_mean, prm, aug, dx)
        return np.array([dx[X_W_mm], dx[X_PA_Pa]])

    centre = ctl.valve_centre_mV
    steps = (1e-4, 1.0)  # mm, Pa
    A = np.zeros((2, 2))
    for j, (idx, h) in enumerate(((X_W_mm, steps[0]), (X_PA_Pa, steps[1]))):
        xp, xm = x0.copy(), x0.copy()
        xp[idx] += h
        xm[idx] -= h
        A[:, j] = (f(xp, centre) - f(xm, centre)) / (2 * h)
    d_mV = 10.0
    hi, lo = pb.valve.deadband_hi_mV, pb.valve.deadband_lo_mV
    b_fill = (f(x0, hi + 2 * d_mV) - f(x0, hi + d_mV)) / d_mV  # the opening is linear in u outside the band
    b_vent = (f(x0, lo - d_mV) - f(x0, lo - 2 * d_mV)) / d_mV

    def v_of(wv: float) -> float:
        return float(volume_coordinate_mL(wv, prm))

    def pf_mmHg(x: np.ndarray) -> float:
        return (x[X_PA_Pa] - prm_atm + elastic_pressure_Pa(x[X_W_mm], prm, aug)) / PA_PER_MMHG

    from ref.plant_params import P_P_ATM_Pa

    prm_atm = prm[P_P_ATM_Pa]
    c_v = np.array([(v_of(w + steps[0]) - v_of(w - steps[0])) / (2 * steps[0]), 0.0])
    c_p = np.zeros(2)
    for j, (idx, h) in enumerate(((X_W_mm, steps[0]), (X_PA_Pa, steps[1]))):
        xp, xm = x0.copy(), x0.copy()
        xp[idx] += h
        xm[idx] -= h
        c_p[j] = (pf_mmHg(xp) - pf_mmHg(xm)) / (2 * h)
    c_e = slope_eff * c_p - c_v
    return LinearPlant(A, b_fill, b_vent, c_e, pb.valve.spool_tau_s,
                       {"p_fluid_mmHg": p_f / PA_PER_MMHG, "v_mL": v_star, "w_mm": w, "q_mean_mL_s": q_mean * 1e6,
                        "set_point_clamped": slope_eff == 0.0})


def discretise(a: np.ndarray, b: np.ndarray, c: np.ndarray, ts_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (matrix exponential of the augmented matrix)."""
    from scipy.linalg import expm

    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a * ts_s
    m[:n, n] = b * ts_s
    e = expm(m)
    return e[:n, :n], e[:n, n], c


def pi_response(g: Gains, z: np.ndarray) -> np.ndarray:
    """The firmware's PI (integrator updated before the output): C(z) = Kp + Ki Ts z/(z-1)."""
    return g.kp_mV_per_mL + g.ki_ts_mV_per_mL * z / (z - 1.0)


def margins_from_response(w: np.ndarray, L: np.ndarray) -> dict:
    """Gain and phase margins of an open loop ``L`` sampled on an increasing frequency grid ``w``.

    Phase crossovers: where the unwrapped phase crosses -180 deg (mod 360); the gain margin is
    the smallest ``-20 log10 |L|`` among those with ``|L| < 1`` (upper margin) and, if the loop is
    conditionally stable, the gain-reduction margin ``20 log10 |L|`` among those with ``|L| > 1``.
    Gain crossovers: where ``|L|`` crosses 1; the phase margin is the smallest ``180 + arg L``.
    Linear interpolation between grid points.
    """
    mag = np.abs(L)
    ph = np.unwrap(np.angle(L))
    gm_up, gm_low, w_pc = math.inf, math.inf, math.nan
    # distance to the nearest odd multiple of pi
    k = np.round((ph + math.pi) / (2 * math.pi))
    d = ph + math.pi - 2 * math.pi * k
    crossings = []
    for i in range(len(w) - 1):
        if k[i] == k[i + 1] and d[i] * d[i + 1] < 0 or d[i] == 0.0:
            f = d[i] / (d[i] - d[i + 1]) if d[i] != d[i + 1] else 0.0
            crossings.append((math.log10(mag[i]) + f * (math.log10(mag[i + 1]) - math.log10(mag[i])),
                              w[i] + f * (w[i + 1] - w[i])))
    if abs(d[-1]) < 1e-9:  # a discrete loop is real at the Nyquist frequency: a crossing there
        crossings.append((math.log10(mag[-1]), w[-1]))
    for lm, wc in crossings:
        # |L| < 1 at -180 deg: the gain may grow by -20 log|L|; |L| > 1 there: the margin is negative
        # when it is the last (highest) crossing -- the Nyquist plot encircles -1 -- else a gain-reduction margin
        if lm < 0 or wc == crossings[-1][1]:
            if -20 * lm < gm_up:
                gm_up, w_pc = -20 * lm, wc
        else:
            gm_low = min(gm_low, 20 * lm)
    pm, w_gc = math.inf, math.nan
    lmag = np.log10(np.maximum(mag, 1e-300))
    for i in range(len(w) - 1):
        if lmag[i] * lmag[i + 1] < 0 or lmag[i] == 0.0:
            f = lmag[i] / (lmag[i] - lmag[i + 1]) if lmag[i] != lmag[i + 1] else 0.0
            phc = ph[i] + f * (ph[i + 1] - ph[i])
            m = math.degrees(phc + math.pi)
            m = (m + 180.0) % 360.0 - 180.0
            if m < pm:
                pm, w_gc = m, w[i] + f * (w[i + 1] - w[i])
    return {"gm_dB": gm_up, "gm_low_dB": gm_low, "pm_deg": pm, "w_pc_rad_s": w_pc, "w_gc_rad_s": w_gc}


def closed_loop_radius(ad: np.ndarray, bd: np.ndarray, cd: np.ndarray, g: Gains) -> float:
    """Spectral radius of plant (ZOH) + PI in closed loop, u = -C e convention of ``loop_margins``."""
    n = ad.shape[0]
    m = np.zeros((n + 1, n + 1))
    kp, ki = g.kp_mV_per_mL, g.ki_ts_mV_per_mL
    # u_k = Kp e_k + I_k, I_k = I_{k-1} + Ki Ts e_k, e_k = cd x_k  (the plant's e; the set point is the input)
    m[:n, :n] = ad + np.outer(bd, (kp + ki) * cd)
    m[:n, n] = bd
    m[n, :n] = ki * cd
    m[n, n] = 1.0
    return float(np.max(np.abs(np.linalg.eigvals(m))))


def loop_margins(lp: LinearPlant, g: Gains, side: str, n_w: int = 3000) -> dict:
    """Margins of the loop broken at the valve command: ``L(z) = -C(z) G(z)``, G from u to e (ZOH)."""
    a, b, c = lp.state_space(side)
    ad, bd, cd = discretise(a, b, c, g.ts_s)
    w = np.logspace(-3, math.log10(math.pi / g.ts_s), n_w)
    w[-1] = math.pi / g.ts_s  # exactly Nyquist: z = -1
    z = np.exp(1j * w * g.ts_s)
    eye = np.eye(ad.shape[0])
    G = np.array([cd @ np.linalg.solve(zi * eye - ad, bd) for zi in z])
    L = -pi_response(g, z) * G
    out = margins_from_response(w, L)
    out["radius"] = closed_loop_radius(ad, bd, cd, g)
    out["stable"] = out["radius"] < 1.0
    return out


def worst_margins(lp: LinearPlant, g: Gains) -> dict:
    """The smaller margins of the filling and the venting side."""
    f, v = loop_margins(lp, g, "fill"), loop_margins(lp, g, "vent")
    return {"gm_dB": min(f["gm_dB"], v["gm_dB"]), "pm_deg": min(f["pm_deg"], v["pm_deg"]),
            "gm_low_dB": min(f["gm_low_dB"], v["gm_low_dB"]), "stable": f["stable"] and v["stable"],
            "radius": max(f["radius"], v["radius"]), "fill": f, "vent": v}


# ---- evaluation and search ------------------------------------------------------------------------
@dataclass
class Evaluation:
    gains: Gains
    steps: list[StepResult]
    margins: list[dict]

    @property
    def worst_rms_e_mL(self) -> float:
        return max(s.rms_e_mL for s in self.steps)

    @property
    def worst_max_e_mL(self) -> float:
        return max(s.max_e_mL for s in self.steps)

    @property
    def worst_settling_beats(self) -> int:
        return max(s.settling_beats for s in self.steps)

    @property
    def min_gm_dB(self) -> float:
        return min(m["gm_dB"] for m in self.margins)

    @property
    def min_pm_deg(self) -> float:
        return min(m["pm_deg"] for m in self.margins)

    @property
    def stable(self) -> bool:
        return all(m["stable"] for m in self.margins) and not any(s.diverged for s in self.steps)

    @property
    def feasible(self) -> bool:
        return self.stable and self.min_gm_dB >= MIN_GM_dB and self.min_pm_deg >= MIN_PM_deg

    @property
    def mean_rms_e_mL(self) -> float:
        return float(np.mean([s.rms_e_mL for s in self.steps]))

    @property
    def mean_slope_err_rel(self) -> float:
        return float(np.mean([s.slope_err_rel for s in self.steps]))

    def cost(self) -> float:
        """CHOICE: the mean over the grid of the rms tracking error (mL), plus 0.5 mL per beat of
        settling beyond the first (the transition beat), plus 20 mL per unit of the worst relative
        error of the per-beat regressed slopes (the compliance the bench emulates: 3 % costs as much
        as 0.6 mL rms); each averaged over the points; infeasible designs cost infinity. The mean,
        not the worst case: at the fastest, largest-stroke corner the valve's flow capacity, not the
        gains, limits tracking, and a worst-case cost would only see that corner."""
        if not self.feasible:
            return math.inf
        return (self.mean_rms_e_mL + 0.5 * float(np.mean([max(0, s.settling_beats - 1) for s in self.steps]))
                + SLOPE_COST_mL * self.mean_slope_err_rel)

    def summary(self) -> dict:
        return {"gains": self.gains.as_dict(), "mean_rms_e_mL": self.mean_rms_e_mL,
                "mean_slope_err_rel": self.mean_slope_err_rel,
                "worst_rms_e_mL": self.worst_rms_e_mL,
                "worst_max_e_mL": self.worst_max_e_mL, "worst_settling_beats": self.worst_settling_beats,
                "min_gm_dB": self.min_gm_dB, "min_pm_deg": self.min_pm_deg, "stable": self.stable,
                "feasible": self.feasible, "cost": self.cost(),
                "points": [dict(s.summary(), **{"gm_dB": m["gm_dB"], "pm_deg": m["pm_deg"],
                                                "gm_fill_dB": m["fill"]["gm_dB"], "gm_vent_dB": m["vent"]["gm_dB"],
                                                "pm_fill_deg": m["fill"]["pm_deg"], "pm_vent_deg": m["vent"]["pm_deg"],
                                                "radius": m["radius"]})
                           for s, m in zip(self.steps, self.margins)]}


def _not_simulated(op: OperatingPoint, beats_after: int, unstable: bool) -> StepResult:
    """The result of a candidate the linearised loop already rules out (no simulation run)."""
    return StepResult(op, math.inf, math.inf, math.inf, beats_after, False, [], [], math.inf, math.nan, unstable)


def evaluate(g: Gains, ops: Sequence[OperatingPoint], *, bench: Bench = BENCH, linear: Sequence[LinearPlant] | None = None,
             beats_after: int = 6, seed: int = 0, skip_unstable: bool = True) -> Evaluation:
    lps = list(linear) if linear is not None else [linearise(op, bench) for op in ops]
    margins = [worst_margins(lp, g) for lp in lps]
    if skip_unstable and not all(m["stable"] for m in margins):
        return Evaluation(g, [_not_simulated(op, beats_after, True) for op in ops], margins)
    steps = [simulate_step(op, g, bench=bench, seed=seed, beats_after=beats_after) for op in ops]
    return Evaluation(g, steps, margins)


def search(ops: Sequence[OperatingPoint], *, quick: bool = False, bench: Bench = BENCH, seed: int = 0,
           log=None) -> tuple[Evaluation, list[dict]]:
    """Coarse grid over (Kp, Ki), then two refinements around the best; every candidate rounded first.

    The margins of the linearised loop are checked before any simulation (cheap), so unstable or
    under-margined gains cost nothing. Returns the best evaluation and every candidate's summary.
    """
    lps = [linearise(op, bench) for op in ops]
    lim = gain_limits(bench=bench)
    kp_hi = min(300.0, lim["kp_max_mV_per_mL"] * 0.99)
    kps = np.linspace(-kp_hi, -40.0, 5 if quick else 8)
    ki_hi = lim["ki_max_mV_per_mL_s"] * 0.95
    kis = -np.array([5.0, 40.0, 160.0, ki_hi] if quick else [2.0, 10.0, 40.0, 120.0, 300.0, ki_hi])
    beats_after = 4 if quick else 6
    seen: dict[tuple, Evaluation] = {}
    table: list[dict] = []

    def run(kp: float, ki: float) -> Evaluation | None:
        kp = float(np.clip(kp, -kp_hi, -1.0))
        ki = float(np.clip(ki, -lim["ki_max_mV_per_mL_s"] * 0.99, 0.0))
        g = Gains.design(kp, ki, bench=bench)
        key = (g.kp_q8_7, g.ki_q0_15)
        if key in seen:
            return seen[key]
        margins = [worst_margins(lp, g) for lp in lps]
        ok = all(m["stable"] for m in margins) and min(m["gm_dB"] for m in margins) >= MIN_GM_dB \
            and min(m["pm_deg"] for m in margins) >= MIN_PM_deg
        if ok:
            ev = Evaluation(g, [simulate_step(op, g, bench=bench, seed=seed, beats_after=beats_after) for op in ops],
                            margins)
        else:  # not simulated: the linearised loop already rules it out
            unstable = not all(m["stable"] for m in margins)
            ev = Evaluation(g, [_not_simulated(op, beats_after, unstable) for op in ops], margins)
        seen[key] = ev
        table.append({"kp_mV_per_mL": g.kp_mV_per_mL, "ki_mV_per_mL_s": g.ki_mV_per_mL_s, "kp_q8_7": g.kp_q8_7,
                      "ki_q0_15": g.ki_q0_15, "feasible": ev.feasible, "cost": ev.cost(),
                      "worst_rms_e_mL": ev.worst_rms_e_mL if ok else None, "min_gm_dB": ev.min_gm_dB,
                      "min_pm_deg": ev.min_pm_deg})
        if log:
            log(f"  Kp {g.kp_mV_per_mL:8.2f}  Ki {g.ki_mV_per_mL_s:8.2f}  cost {ev.cost():8.3f}  "
                f"GM {ev.min_gm_dB:6.1f} dB  PM {ev.min_pm_deg:6.1f} deg")
        return ev

    for kp in kps:
        for ki in kis:
            run(kp, ki)
    best = min(seen.values(), key=lambda e: e.cost())
    dkp = (kps[1] - kps[0])
    for level in range(1 if quick else 2):
        dkp /= 2.0
        kp0, ki0 = best.gains.kp_mV_per_mL, best.gains.ki_mV_per_mL_s
        for a in (-1, 0, 1):
            for b in (0.5, 1.0, 2.0) if level == 0 else (0.75, 1.0, 1.33):
                run(kp0 + a * dkp, ki0 * b if ki0 != 0 else -b)
        best = min(seen.values(), key=lambda e: e.cost())
    return best, table


# ---- robustness over the bench's (estimate) parameters ---------------------------------------------
ESTIMATES = ("spring_k", "va0", "valve_C", "orifice", "spool_tau", "deadband_lo", "deadband_hi")
ROBUST_REL = 0.20  # +-20 %


def perturbed_bench(op: OperatingPoint, rel: dict[str, float], bench: Bench = BENCH) -> Bench:
    """The plant's bench at ``op`` with the *(estimate)* parameters scaled by ``1 + rel[name]``.

    CHOICE: the dead-band edges move by ``rel`` times the band's WIDTH (165 mV), each on its own,
    so the band widens, narrows or shifts; 20 % of the edge voltage itself (~470 mV) would put
    an edge beyond the valve centre.
    """
    b = plant_bench(op, bench)
    r = {k: float(rel.get(k, 0.0)) for k in ESTIMATES}
    v = b.valve
    width = v.deadband_hi_mV - v.deadband_lo_mV
    return replace(b, membrane=replace(b.membrane, spring_lbf_per_in=b.membrane.spring_lbf_per_in * (1 + r["spring_k"])),
                   air=replace(b.air, v_air0_mL=b.air.v_air0_mL * (1 + r["va0"])),
                   loop=replace(b.loop, orifice_area_in2=b.loop.orifice_area_in2 * (1 + r["orifice"])),
                   valve=replace(v, sonic_conductance_m3_per_s_Pa=v.sonic_conductance_m3_per_s_Pa * (1 + r["valve_C"]),
                                 spool_tau_s=v.spool_tau_s * (1 + r["spool_tau"]),
                                 deadband_lo_mV=v.deadband_lo_mV + r["deadband_lo"] * width,
                                 deadband_hi_mV=v.deadband_hi_mV + r["deadband_hi"] * width))


def robustness_samples(n_random: int, seed: int = 0) -> list[dict[str, float]]:
    """Each estimate alone at -20 % and +20 %, then ``n_random`` joint draws uniform in +-20 %."""
    out = []
    for k in ESTIMATES:
        for sgn in (-1.0, 1.0):
            out.append({k: sgn * ROBUST_REL})
    rng = np.random.default_rng(seed)
    for _ in range(n_random):
        out.append({k: float(x) for k, x in zip(ESTIMATES, rng.uniform(-ROBUST_REL, ROBUST_REL, len(ESTIMATES)))})
    return out


def robustness(g: Gains, ops: Sequence[OperatingPoint], samples: Sequence[dict], *, bench: Bench = BENCH,
               beats_after: int = 5, seed: int = 0) -> dict:
    """Tracking and margins of ``g`` (the controller's bench nominal) on every perturbed plant."""
    rows = []
    for op in ops:
        for rel in samples:
            pb = perturbed_bench(op, rel, bench)
            m = worst_margins(linearise(op, bench, pb), g)
            st = simulate_step(op, g, bench=bench, plant=pb, seed=seed, beats_after=beats_after)
            rows.append({"op": op.label(), "perturbation": {k: round(v, 4) for k, v in rel.items()},
                         "rms_e_mL": st.rms_e_mL, "max_e_mL": st.max_e_mL, "settling_beats": st.settling_beats,
                         "slope_err_rel": st.slope_err_rel, "gm_dB": m["gm_dB"], "pm_deg": m["pm_deg"],
                         "stable": m["stable"] and not st.diverged})
    worst = max(rows, key=lambda r: r["rms_e_mL"])
    return {"n": len(rows), "worst_rms_e_mL": worst["rms_e_mL"], "worst_rms_case": worst,
            "worst_max_e_mL": max(r["max_e_mL"] for r in rows),
            "worst_settling_beats": max(r["settling_beats"] for r in rows),
            "min_gm_dB": min(r["gm_dB"] for r in rows), "min_pm_deg": min(r["pm_deg"] for r in rows),
            "all_stable": all(r["stable"] for r in rows), "rows": rows}


# ---- the whole design run -----------------------------------------------------------------------------
def _finite(x):
    """JSON-safe: inf/nan -> None, numpy scalars -> Python."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def tune(quick: bool = False, *, bench: Bench = BENCH, seed: int = 0, log=None) -> dict:
    """Search, compare with the paper's gains, check robustness; the result as a JSON-ready dict."""
    import time

    t0 = time.time()
    ops = design_grid(quick)
    paper = Gains.design(PAPER_KP_mV_per_mL, PAPER_KI_mV_per_mL_s, bench=bench)
    beats_after = 4 if quick else 6
    lps = [linearise(op, bench) for op in ops]
    ev_paper = evaluate(paper, ops, bench=bench, linear=lps, beats_after=beats_after, seed=seed, skip_unstable=False)
    if log:
        log(f"paper gains: mean rms {ev_paper.mean_rms_e_mL:.3f} mL, GM {ev_paper.min_gm_dB:.1f} dB, "
            f"PM {ev_paper.min_pm_deg:.1f} deg; searching ...")
    best, table = search(ops, quick=quick, bench=bench, seed=seed, log=log)
    if not math.isfinite(best.cost()):
        raise KitError("no candidate met the margin constraints", field="gains",
                       value=(MIN_GM_dB, MIN_PM_deg))
    ev_tuned = best  # simulated in the search with the same operating points, beats and seed
    bit_exact = {}
    for name, g in (("paper", paper), ("tuned", best.gains)):
        rows = []
        for op in ops:
            st = simulate_step(op, g, bench=bench, seed=seed, beats_after=beats_after, controller="bit_exact")
            rows.append({"op": op.label(), "rms_e_mL": st.rms_e_mL, "max_e_mL": st.max_e_mL,
                         "settling_beats": st.settling_beats, "slope_err_rel": st.slope_err_rel})
        bit_exact[name] = {"mean_rms_e_mL": float(np.mean([r["rms_e_mL"] for r in rows])),
                           "worst_max_e_mL": max(r["max_e_mL"] for r in rows),
                           "worst_settling_beats": max(r["settling_beats"] for r in rows),
                           "mean_slope_err_rel": float(np.mean([r["slope_err_rel"] for r in rows])), "points": rows}
    rops = [ops[0]] if quick else [ops[0], OperatingPoint(2.4, 40.0, 100.0), OperatingPoint(0.6, 120.0, 100.0)]
    samples = robustness_samples(0 if quick else 8, seed)
    rob = {name: robustness(g, rops, samples, bench=bench, beats_after=4 if quick else 5, seed=seed)
           for name, g in (("paper", paper), ("tuned", best.gains))}
    res = {
        "quick": quick,
        "constraints": {"min_gm_dB": MIN_GM_dB, "min_pm_deg": MIN_PM_deg, "kp_format": "Q8.7 DAC codes/mL (int16)",
                        "ki_format": "Ki*Ts in Q0.15 DAC codes/(mL tick) (int16)", "dac_codes": bench.converters.dac_codes,
                        "deadband_mV": [bench.valve.deadband_lo_mV, bench.valve.deadband_hi_mV],
                        "settle_tol_rel": SETTLE_TOL_REL, **gain_limits(bench=bench)},
        "design": {"p_mean_mmHg": DESIGN_P_MEAN_mmHg, "v_mid_mL": DESIGN_V_MID_mL, "beats_after": beats_after,
                   "points": [{"label": op.label(), "slope": op.slope, "prev_slope": op.prev_slope,
                               "rate_bpm": op.rate_bpm, "stroke_mL": op.stroke_mL, "intercept_mL": op.intercept_mL,
                               "orifice_in2": op.orifice_in2(bench)} for op in ops]},
        "paper": ev_paper.summary(),
        "tuned": ev_tuned.summary(),
        "bit_exact": bit_exact,
        "robustness": {"samples": samples, "ops": [op.label() for op in rops],
                       **{k: {kk: vv for kk, vv in v.items()} for k, v in rob.items()}},
        "search": table,
        "runtime_s": None,
    }
    res["runtime_s"] = round(time.time() - t0, 1)
    return _finite(res)


def step_traces(g_list: Sequence[tuple[str, Gains]], op: OperatingPoint, bench: Bench = BENCH, seed: int = 0,
                beats_after: int = 4) -> dict[str, StepResult]:
    return {name: simulate_step(op, g, bench=bench, seed=seed, beats_after=beats_after, keep_trace=True)
            for name, g in g_list}


def figures(res: dict, bench: Bench = BENCH) -> list[tuple]:
    """(figure, name, caption) for the design run: search map, margins per point, step, robustness."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = []
    pg, tg = res["paper"]["gains"], res["tuned"]["gains"]
    # 1. search map
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    rows = res["search"]
    feas = [r for r in rows if r["feasible"] and r["cost"] is not None]
    bad = [r for r in rows if not (r["feasible"] and r["cost"] is not None)]
    if feas:
        sc = ax.scatter([-r["kp_mV_per_mL"] for r in feas], [-r["ki_mV_per_mL_s"] for r in feas],
                        c=[r["cost"] for r in feas], cmap="viridis_r", s=40)
        fig.colorbar(sc, ax=ax, label="cost (mL): rms tracking + settling + slope error")
    ax.scatter([-r["kp_mV_per_mL"] for r in bad], [-r["ki_mV_per_mL_s"] for r in bad], marker="x", c="0.6",
               label=f"margins below {MIN_GM_dB:g} dB / {MIN_PM_deg:g} deg")
    ax.scatter([-pg["kp_mV_per_mL"]], [-pg["ki_mV_per_mL_s"]], marker="s", facecolor="none", edgecolor="r", s=120,
               label="paper (-200.5, -24.8)")
    ax.scatter([-tg["kp_mV_per_mL"]], [-tg["ki_mV_per_mL_s"]], marker="*", c="k", s=160, label="tuned")
    ax.set_xlabel("-Kp (mV/mL)")
    ax.set_ylabel("-Ki (mV/(mL s))")
    ax.set_yscale("symlog", linthresh=1.0)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3)
    out.append((fig, "tune_search", "Candidate gains (rounded to Q8.7 / Q0.15) and their cost on the design grid."))
    # 2. margins per operating point
    fig, axs = plt.subplots(1, 2, figsize=(9, 3.4))
    labels = [p["op"] for p in res["tuned"]["points"]]
    x = np.arange(len(labels))
    for ax, key, lim, unit in ((axs[0], "gm_dB", MIN_GM_dB, "dB"), (axs[1], "pm_deg", MIN_PM_deg, "deg")):
        for off, name, colour in ((-0.2, "paper", "tab:red"), (0.2, "tuned", "k")):
            vals = [p[key] if p[key] is not None else np.nan for p in res[name]["points"]]
            ax.bar(x + off, vals, 0.4, color=colour, alpha=0.7, label=name)
        ax.axhline(lim, ls="--", c="0.5")
        ax.set_xticks(x, [lb.replace(" mL/mmHg, ", "\n").replace(" bpm, ", " bpm\n") for lb in labels], fontsize=6,
                      rotation=60)
        ax.set_ylabel(f"{'gain' if key == 'gm_dB' else 'phase'} margin ({unit})")
        ax.legend(fontsize=7)
    fig.tight_layout()
    out.append((fig, "tune_margins", "Worst (filling/venting side) margins of the linearised loop at each operating "
                                     "point; dashed: the design constraint."))
    # 3. step at the centre and at the high-slope corner
    paper = Gains(**pg)
    tuned = Gains(**tg)
    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=False)
    for ax, op in zip(axs, (PAPER_POINT, OperatingPoint(2.4, 40.0, 100.0))):
        tr = step_traces((("paper", paper), ("tuned", tuned)), op, bench)
        for name, colour in (("paper", "tab:red"), ("tuned", "k")):
            t = tr[name].trace
            ax.plot(t["t_s"], t["v_set_mL"] - t["v_mL"], c=colour, lw=0.8, label=f"{name}: V_set - V")
        ax.axvline(op.beat_s, c="0.6", ls=":")
        ax.set_ylabel("tracking error (mL)")
        ax.set_title(op.label(), fontsize=8)
        ax.legend(fontsize=7)
    axs[-1].set_xlabel("t (s); dotted: the set-point change")
    fig.tight_layout()
    out.append((fig, "tune_step", "Volume tracking error through a set-point change (true volume, 512 Hz)."))
    # 4. robustness
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for name, colour, off in (("paper", "tab:red", -0.2), ("tuned", "k", 0.2)):
        rr = res["robustness"][name]["rows"]
        ax.bar(np.arange(len(rr)) + off, [r["rms_e_mL"] for r in rr], 0.4, color=colour, alpha=0.7, label=name)
    ax.set_xlabel("perturbed plant (one-at-a-time +-20 %, then joint draws; per operating point)")
    ax.set_ylabel("rms tracking error (mL)")
    ax.legend(fontsize=7)
    out.append((fig, "tune_robust", "Tracking on plants with the bench's (estimate) parameters off by up to 20 %."))
    return out
