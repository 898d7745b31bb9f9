"""The nominal plant of bench.md as numba kernels: named right-hand-side terms and a fixed-step integrator.

State ``x`` (float64[NX]): ``X_W_mm`` membrane centre deflection (mm, + into the
air chamber), ``X_PA_Pa`` air-chamber absolute pressure, ``X_AUG0..`` spare
states for effect families (derivative 0 in the nominal model), ``X_SPOOL_mV``
valve spool position expressed as the command it settles to (mV).

Equations (nominal, SI):
- membrane force balance  ``P_f = P_a + k w / A0`` (``elastic_pressure_Pa``),
  ``P_a`` gauge = ``X_PA_Pa - P_atm``;
- volume balance  ``dVm/dt = Q_in - Q_out``, so ``dw/dt = (Q_in - Q_out) / Vm'(w)``;
- orifice  ``P_f - P_res = rho/(2 A_eq^2) Q|Q|`` (``orifice_flow_m3s``);
- air chamber, isothermal ideal gas, ``Va = Va0 - Vm(w)``:
  ``dP_a/dt = n (R T m_dot - P_a dVa/dt) / Va`` with ``n = 1`` (``gas_dp_dt``);
- ``m_dot`` = ISO 6358 valve flow from the 25 psig supply and to atmosphere by
  the spool's signed opening, plus the relief valve at 7 psi (``air_mass_flow_kg_s``);
- spool: first order from command to position, ``tau = 0.83 ms``.

Scheme (CHOICE): the controller's command is held for the 2 ms tick (ZOH), so
the spool's first-order lag is integrated EXACTLY inside the tick,
``us(t) = u + (us0 - u) exp(-(t - t0)/tau)``; the two remaining states go by
classical RK4, the tick cut at the kinks of the right-hand side (spool crossing
a dead-band edge, computed from the exact spool solution; pump systole start and
end), each piece in equal steps of at most ``tick/n_sub`` (default 1: one RK4
step per 2 ms tick between kinks; ``ref.closed_loop.DEFAULT_N_SUB``).
RK4's mid-stage spool value is chosen so that its Simpson weights integrate the
exponential spool motion exactly (the valve flow is linear in the spool position
between kinks), which removes the error the 0.83 ms spool transient would
otherwise put into the air pressure. Signals at instants inside a step (the
512 Hz logger) come from a side step of the same scheme from the step's start,
so the trajectory does not depend on the logger's phase. The derivative at a
step's end is the next step's first stage (first-same-as-last), carried across
ticks too (the right-hand side is continuous in time: spool and pump flow are);
``invalidate_derivative(work)`` after changing ``prm`` or ``x`` from outside.
Convergence (halving the step) is shown by ``tests/test_plant_convergence.py``
and the scheme is cross-checked against ``ref.plant_scipy`` (solve_ivp).

Augmentations (effects.md families, issue 6): every term above reads the
``aug`` vector of ``ref.plant_params`` (all zero = the nominal model); a family
owns ``A_*`` slots, adds its physics inside the named term it changes behind an
``if aug[slot] != 0.0`` branch (so the nominal arithmetic is untouched, bit for
bit), and uses the ``X_AUG0..`` states if it needs a state; see
``ref/plant_params.py`` for the slot list. The families with states or outside
the right-hand side:
- membrane_viscoelasticity ``R_v``: ``P_f - P_a = k w/A0 (+k3 w^3) + R_v dVm/dt``; with
  ``dVm/dt = Q_in - Q_out`` and the orifice law this is the orifice with the extra linear
  resistance ``R_v`` (closed form, ``outflow_m3s``); the fluid tap sees the same ``P_f``;
- fluid_inertance ``L`` (outlet line): ``L dQ_out/dt = P_f - P_res - (r Q + K Q|Q|)``,
  ``Q_out`` the RK4 state ``X_QOUT_m3s``;
- trapped_air ``V_b0``: an isothermal bubble ``V_b = V_b0 P_atm / (P_atm + P_f)`` in the
  hydraulic side, so ``Vm' dw/dt - dV_b/dP_f (dP_a/dt + p_el' dw/dt) = Q_in - Q_out`` is
  solved for ``dw/dt`` together with the gas law (rhs);
- pneumatic_line ``T_d``: the spool follows the command of ``T_d`` ago (command history
  ``X_UHIST0..``, the tick cut at the delay's fraction, ``advance_tick``); the line's dead
  volume ``A_PNEU_DEAD_m3`` adds to the gas volume;
- valve_hysteresis ``b``: the spool's command passes a play of width ``b``,
  ``u_b = clamp(u_b, u - b/2, u + b/2)`` per tick (``X_BACKLASH_mV``, ``advance_tick``);
- sensor_lag ``tau`` per channel: ``tau dy/dt = x - y`` on the sensed value (RK4 states
  ``X_LAG_*``); the ``measured_*`` functions (controller ADC and logger) read ``y``;
- channel_skew: the logger samples a channel ``s`` after its instant (``ref.closed_loop``).
The family states are primed from the plant state once (``prime_aug_states``:
quasi-static outflow, settled filters, play and history at the command).

Never: allocates inside the per-substep functions, adds sensor noise (the
runner does, ``ref.noise``), or decides anything the controller decides.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ref.plant_params import (A_AIR_LEAK_C, A_ELASTIC_K3_Pa_per_mm3, A_EXHAUST_C_REL, A_GAIN_REL_AIR,
                              A_GAIN_REL_DEFL, A_GAIN_REL_FLUID, A_GAS_N_MINUS_1, A_INERTANCE_Pa_s2_per_m3,
                              A_LAG_TAU_AIR_s, A_LAG_TAU_DEFL_s, A_LAG_TAU_FLUID_s, A_OFFSET_AIR_mmHg,
                              A_OFFSET_DEFL_mm, A_OFFSET_FLUID_mmHg, A_ORIF_LAMINAR_Pa_s_per_m3,
                              A_PNEU_DEAD_m3, A_PNEU_DELAY_s, A_SERIES_R_Pa_s_per_m3, A_SUPPLY_DROOP_REL,
                              A_TRAPPED_AIR_m3, A_VALVE_BACKLASH_mV, A_VISCO_Pa_s_per_m3, P_DB_HI_mV,
                              P_DB_LO_mV, P_EXHAUST_Pa, P_INV_1MB, P_INV_EXH_SPAN, P_INV_SUP_SPAN,
                              P_K_EL_Pa_per_mm, P_ORIF_INV_K, P_ORIF_K, P_P_ATM_Pa, P_P_RES_Pa,
                              P_PUMP_NEXT_PERIOD_s, P_PUMP_NEXT_TS_s, P_PUMP_PERIOD_s, P_PUMP_T0_s,
                              P_PUMP_T_SWITCH_s, P_PUMP_TS_s, P_RELIEF_C, P_RELIEF_OPEN_Pa, P_RELIEF_SPAN_Pa,
                              P_RT, P_SPOOL_TAU_s, P_SUPPLY_Pa, P_VA0_m3, P_VA_MIN_m3, P_VALVE_B, P_VALVE_C,
                              P_VALVE_K, P_VM_C1, P_VM_C3, P_VM_C5, P_VM_ZERO_m3)
from ref.bench_params import LMIN_PER_M3S, ML_PER_M3, PA_PER_MMHG
from ref.pump import promote_pump_setting, pump_flow_m3s, pump_piece
from ref.valve import exhaust_opening, iso6358_kg_s, relief_opening, supply_opening

X_W_mm = 0
X_PA_Pa = 1
X_AUG0 = 2  # states X_AUG0.. of the effect families (0 and unused in the nominal model)
X_QOUT_m3s = 2  # fluid_inertance: outflow through the outlet line (integrated)
X_LAG_FLUID_Pa = 3  # sensor_lag: low-passed sensed fluid pressure, gauge Pa (integrated)
X_LAG_AIR_Pa = 4  # sensor_lag: low-passed air gauge pressure, Pa (integrated)
X_LAG_DEFL_mm = 5  # sensor_lag: low-passed deflection, mm (integrated)
X_BACKLASH_mV = 6  # valve_hysteresis: the command after the valve's play (not integrated)
X_SPOOL_mV = 7  # not integrated by RK4 (exact solution)
X_AUG_READY = 8  # 1 once the family states above were primed from the plant state (prime_aug_states)
X_UHIST0 = 9  # pneumatic_line: commands of the N_UHIST previous ticks, newest first (not integrated)
N_UHIST = 16
NX = X_UHIST0 + N_UHIST
# States 0..N_INTEGRATED-1 go through RK4: w and P_a, and the family states (derivative 0 and value 0
# in the nominal model, so w and P_a are computed exactly as with two states).
N_INTEGRATED = 6
W_K1, W_K2, W_K3, W_K4, W_XT, W_XNEW, W_SIDE, W_FNEW, W_FLAGS = range(9)
N_WORK = 9

MMHG = PA_PER_MMHG

# Logged plant signals at a logger instant (before sensor noise): column indices.
L_T_s = 0
L_P_FLUID_mmHg = 1  # what the fluid transducer measures (incl. sensor-layer effects)
L_P_AIR_mmHg = 2
L_W_mm = 3
L_Q_IN_Lmin = 4
L_U_mV = 5  # command in effect (ZOH)
L_SPOOL_mV = 6
L_Q_OUT_Lmin = 7
L_V_mL = 8  # true volume coordinate
N_LOG = 9


# ---- named terms ----------------------------------------------------------------
@njit(cache=True, inline='always')
def vm_m3(w_mm: float, prm: np.ndarray) -> float:
    w2 = w_mm * w_mm
    return w_mm * (prm[P_VM_C1] + w2 * (prm[P_VM_C3] + w2 * prm[P_VM_C5]))


@njit(cache=True, inline='always')
def dvm_dw_m3_per_mm(w_mm: float, prm: np.ndarray) -> float:
    w2 = w_mm * w_mm
    return prm[P_VM_C1] + w2 * (3.0 * prm[P_VM_C3] + 5.0 * w2 * prm[P_VM_C5])


@njit(cache=True, inline='always')
def volume_coordinate_mL(w_mm: float, prm: np.ndarray) -> float:
    return (vm_m3(w_mm, prm) - prm[P_VM_ZERO_m3]) * ML_PER_M3


@njit(cache=True, inline='always')
def elastic_pressure_Pa(w_mm: float, prm: np.ndarray, aug: np.ndarray) -> float:
    """``P_f - P_a``: the nominal linear spring ``k w / A0`` (+ membrane_nonlinear_elasticity)."""
    return prm[P_K_EL_Pa_per_mm] * w_mm + aug[A_ELASTIC_K3_Pa_per_mm3] * w_mm * w_mm * w_mm


@njit(cache=True, inline='always')
def fluid_pressure_Pa(x: np.ndarray, prm: np.ndarray, aug: np.ndarray) -> float:
    """Hydraulic chamber pressure, gauge."""
    return x[X_PA_Pa] - prm[P_P_ATM_Pa] + elastic_pressure_Pa(x[X_W_mm], prm, aug)


@njit(cache=True, inline='always')
def orifice_flow_m3s(dp_Pa: float, prm: np.ndarray, aug: np.ndarray) -> float:
    """Outflow through the peripheral resistance for ``dp = P_f - P_res`` (+ orifice_law laminar part)."""
    r_lin = aug[A_ORIF_LAMINAR_Pa_s_per_m3]
    adp = abs(dp_Pa)
    if r_lin == 0.0:
        q = math.sqrt(adp * prm[P_ORIF_INV_K])
    else:  # |dp| = r|Q| + k Q^2, the root that is >= 0 (written to avoid cancellation)
        q = 2.0 * adp / (r_lin + math.sqrt(r_lin * r_lin + 4.0 * prm[P_ORIF_K] * adp))
    return q if dp_Pa >= 0.0 else -q


@njit(cache=True, inline='always')
def gas_volume_m3(w_mm: float, prm: np.ndarray, aug: np.ndarray) -> float:
    return max(prm[P_VA0_m3] + aug[A_PNEU_DEAD_m3] - vm_m3(w_mm, prm), prm[P_VA_MIN_m3])


@njit(cache=True, inline='always')
def valve_openings(spool_mV: float, prm: np.ndarray) -> tuple[float, float]:
    """The valve's (supply, exhaust) openings (0..1) at spool position ``spool_mV``."""
    return (supply_opening(spool_mV, prm[P_DB_HI_mV], prm[P_INV_SUP_SPAN]),
            exhaust_opening(spool_mV, prm[P_DB_LO_mV], prm[P_INV_EXH_SPAN]))


@njit(cache=True, inline='always')
def air_mass_flow_open_kg_s(pa_Pa: float, s_sup: float, s_exh: float, prm: np.ndarray, aug: np.ndarray) -> float:
    """Net air mass flow into the chamber at the valve's supply and exhaust openings (0..1):
    valve supply + valve exhaust + relief (+ air_leak). Linear in each opening, except through
    supply_droop (the supply pressure sags with ``s_sup``)."""
    c, b, kr, ib = prm[P_VALVE_C], prm[P_VALVE_B], prm[P_VALVE_K], prm[P_INV_1MB]
    patm = prm[P_P_ATM_Pa]
    m = 0.0
    if s_sup > 0.0:
        p_sup = patm + (prm[P_SUPPLY_Pa] - patm) * (1.0 - aug[A_SUPPLY_DROOP_REL] * s_sup)
        m += iso6358_kg_s(p_sup, pa_Pa, c * s_sup, b, kr, ib)
    if s_exh > 0.0:
        m -= iso6358_kg_s(pa_Pa, prm[P_EXHAUST_Pa], c * s_exh * (1.0 + aug[A_EXHAUST_C_REL]), b, kr, ib)
    s_rel = relief_opening(pa_Pa - patm, prm[P_RELIEF_OPEN_Pa], prm[P_RELIEF_SPAN_Pa])
    if s_rel > 0.0:
        m -= iso6358_kg_s(pa_Pa, patm, prm[P_RELIEF_C] * s_rel, b, kr, ib)
    if aug[A_AIR_LEAK_C] != 0.0:
        m -= iso6358_kg_s(pa_Pa, patm, aug[A_AIR_LEAK_C], b, kr, ib)
    return m


@njit(cache=True, inline='always')
def air_mass_flow_kg_s(pa_Pa: float, spool_mV: float, prm: np.ndarray, aug: np.ndarray) -> float:
    """Net air mass flow into the chamber at spool position ``spool_mV`` (``air_mass_flow_open_kg_s``)."""
    s_sup, s_exh = valve_openings(spool_mV, prm)
    return air_mass_flow_open_kg_s(pa_Pa, s_sup, s_exh, prm, aug)


@njit(cache=True, inline='always')
def gas_dp_dt(pa_Pa: float, va_m3: float, m_dot: float, dva_dt: float, prm: np.ndarray,
              aug: np.ndarray) -> float:
    """Air pressure rate: isothermal ideal gas (n = 1) (+ gas_polytropic: n = 1 + aug)."""
    n = 1.0 + aug[A_GAS_N_MINUS_1]
    return n * (prm[P_RT] * m_dot - pa_Pa * dva_dt) / va_m3


@njit(cache=True, inline='always')
def orifice_dp_Pa(q_m3s: float, prm: np.ndarray, aug: np.ndarray) -> float:
    """Pressure drop across the peripheral resistance at flow ``q``: ``r_lin q + rho/(2A^2) q|q|``."""
    return aug[A_ORIF_LAMINAR_Pa_s_per_m3] * q_m3s + prm[P_ORIF_K] * q_m3s * abs(q_m3s)


@njit(cache=True, inline='always')
def outflow_m3s(p_el_Pa: float, q_in_m3s: float, x: np.ndarray, prm: np.ndarray, aug: np.ndarray) -> float:
    """Outflow when fluid_inertance or membrane_viscoelasticity is on (``p_el_Pa`` = P_a gauge + elastic).

    fluid_inertance: the outlet line's flow is a state. membrane_viscoelasticity alone:
    ``P_f = p_el + R_v (Q_in - Q_out)`` and ``P_f - P_res = r Q + K Q|Q|``, i.e. the orifice law
    with the extra linear resistance R_v on ``p_el + R_v Q_in - P_res`` (closed form).
    """
    if aug[A_INERTANCE_Pa_s2_per_m3] != 0.0:
        return x[X_QOUT_m3s]
    return quasi_static_outflow_m3s(p_el_Pa, q_in_m3s, prm, aug)


@njit(cache=True, inline='always')
def quasi_static_outflow_m3s(p_el_Pa: float, q_in_m3s: float, prm: np.ndarray, aug: np.ndarray) -> float:
    """The outflow without the outlet line's inertance (closed form, see ``outflow_m3s``)."""
    rv = aug[A_VISCO_Pa_s_per_m3]
    dp = p_el_Pa + rv * q_in_m3s - prm[P_P_RES_Pa]
    r = aug[A_ORIF_LAMINAR_Pa_s_per_m3] + rv
    adp = abs(dp)
    q = 2.0 * adp / (r + math.sqrt(r * r + 4.0 * prm[P_ORIF_K] * adp))
    return q if dp >= 0.0 else -q


@njit(cache=True, inline='always')
def fluid_pressure_dyn_Pa(x: np.ndarray, q_in_m3s: float, prm: np.ndarray, aug: np.ndarray) -> float:
    """Hydraulic chamber pressure, gauge, with the membrane's viscous term ``R_v dVm/dt`` (if on)."""
    p = fluid_pressure_Pa(x, prm, aug)
    if aug[A_VISCO_Pa_s_per_m3] != 0.0:
        p += aug[A_VISCO_Pa_s_per_m3] * (q_in_m3s - outflow_m3s(p, q_in_m3s, x, prm, aug))
    return p


@njit(cache=True, inline='always')
def sensed_fluid_Pa(x: np.ndarray, q_in_m3s: float, prm: np.ndarray, aug: np.ndarray) -> float:
    """What the fluid tap sees before gain/offset and sensor lag: P_f (+ series_resistance R_s Q_in)."""
    p = fluid_pressure_dyn_Pa(x, q_in_m3s, prm, aug)
    if aug[A_SERIES_R_Pa_s_per_m3] != 0.0:
        p += aug[A_SERIES_R_Pa_s_per_m3] * q_in_m3s
    return p


@njit(cache=True, inline='always')
def membrane_dp_Pa(x: np.ndarray, q_in_m3s: float, prm: np.ndarray, aug: np.ndarray) -> float:
    """``P_f - P_a``: elastic pressure (+ membrane_viscoelasticity's ``R_v dVm/dt``)."""
    if aug[A_VISCO_Pa_s_per_m3] == 0.0:
        return elastic_pressure_Pa(x[X_W_mm], prm, aug)
    return fluid_pressure_dyn_Pa(x, q_in_m3s, prm, aug) - (x[X_PA_Pa] - prm[P_P_ATM_Pa])


@njit(cache=True, inline='always')
def elastic_stiffness_Pa_per_mm(w_mm: float, prm: np.ndarray, aug: np.ndarray) -> float:
    """``d(P_f - P_a)/dw`` of the elastic term."""
    return prm[P_K_EL_Pa_per_mm] + 3.0 * aug[A_ELASTIC_K3_Pa_per_mm3] * w_mm * w_mm


@njit(cache=True, inline='always')
def volume_and_gas_balance(w_mm: float, pa_Pa: float, dvm_dt_m3s: float, s_sup: float, s_exh: float,
                           prm: np.ndarray, aug: np.ndarray, dx: np.ndarray) -> None:
    """``dx[X_W_mm]`` and ``dx[X_PA_Pa]`` from the membrane's volume rate (no trapped air): the
    volume balance and the air chamber's gas law, shared by ``rhs`` and ``rhs_nominal``."""
    dx[X_W_mm] = dvm_dt_m3s / dvm_dw_m3_per_mm(w_mm, prm)
    va = gas_volume_m3(w_mm, prm, aug)
    dx[X_PA_Pa] = gas_dp_dt(pa_Pa, va, air_mass_flow_open_kg_s(pa_Pa, s_sup, s_exh, prm, aug), -dvm_dt_m3s, prm,
                            aug)


@njit(cache=True, inline='always')
def rhs(t_s: float, x: np.ndarray, spool_mV: float, q_in_m3s: float, prm: np.ndarray, aug: np.ndarray,
        dx: np.ndarray) -> None:
    """Time derivatives of the integrated states (``dx[X_W_mm]``, ``dx[X_PA_Pa]``, spare states).

    The spool position and the pump flow at ``t_s`` are given (the integrator knows them exactly).
    """
    s_sup, s_exh = valve_openings(spool_mV, prm)
    rhs_open(x, s_sup, s_exh, q_in_m3s, prm, aug, dx)


@njit(cache=True, inline='always')
def rhs_open(x: np.ndarray, s_sup: float, s_exh: float, q_in_m3s: float, prm: np.ndarray, aug: np.ndarray,
             dx: np.ndarray) -> None:
    """``rhs`` at the valve's supply and exhaust openings (0..1) instead of the spool position.

    Affine in the air mass flow, so (without supply_droop) affine in each opening: a replay can pass
    openings averaged over a step's spool motion and get the average of the right-hand sides."""
    w = x[X_W_mm]
    pa = x[X_PA_Pa]
    p_f = pa - prm[P_P_ATM_Pa] + elastic_pressure_Pa(w, prm, aug)
    if aug[A_INERTANCE_Pa_s2_per_m3] != 0.0 or aug[A_VISCO_Pa_s_per_m3] != 0.0:
        q_out = outflow_m3s(p_f, q_in_m3s, x, prm, aug)
        if aug[A_VISCO_Pa_s_per_m3] != 0.0:  # membrane_viscoelasticity: P_f - P_a = p_el + R_v dVm/dt
            p_f += aug[A_VISCO_Pa_s_per_m3] * (q_in_m3s - q_out)
    else:
        q_out = orifice_flow_m3s(p_f - prm[P_P_RES_Pa], prm, aug)
    if aug[A_TRAPPED_AIR_m3] == 0.0:
        volume_and_gas_balance(w, pa, q_in_m3s - q_out, s_sup, s_exh, prm, aug, dx)
    else:
        # trapped_air: an isothermal bubble V_b = V_b0 P_atm / (P_atm + P_f) in the hydraulic side, so
        # Vm'(w) dw/dt - dV_b/dP_f dP_f/dt = Q_in - Q_out with dP_f/dt = dP_a/dt + p_el'(w) dw/dt and
        # dP_a/dt = a + b dw/dt (gas law): solved for dw/dt (the bubble adds compliance).
        va = gas_volume_m3(w, prm, aug)
        m_dot = air_mass_flow_open_kg_s(pa, s_sup, s_exh, prm, aug)
        d_vm = dvm_dw_m3_per_mm(w, prm)
        n = 1.0 + aug[A_GAS_N_MINUS_1]
        a_pa = n * prm[P_RT] * m_dot / va
        b_pa = n * pa * d_vm / va
        pf_abs = max(p_f + prm[P_P_ATM_Pa], 0.1 * prm[P_P_ATM_Pa])
        s_b = -aug[A_TRAPPED_AIR_m3] * prm[P_P_ATM_Pa] / (pf_abs * pf_abs)
        wdot = (q_in_m3s - q_out + s_b * a_pa) / (d_vm - s_b * (b_pa + elastic_stiffness_Pa_per_mm(w, prm, aug)))
        dvm_dt = d_vm * wdot
        dx[X_W_mm] = wdot
        dx[X_PA_Pa] = gas_dp_dt(pa, va, m_dot, -dvm_dt, prm, aug)
    dx[X_SPOOL_mV] = 0.0  # exact, outside RK4
    for i in range(X_AUG0, N_INTEGRATED):
        dx[i] = 0.0
    if aug[A_INERTANCE_Pa_s2_per_m3] != 0.0:  # fluid_inertance: L dQ_out/dt = P_f - P_res - dP_orifice(Q_out)
        dx[X_QOUT_m3s] = (p_f - prm[P_P_RES_Pa] - orifice_dp_Pa(q_out, prm, aug)) / aug[A_INERTANCE_Pa_s2_per_m3]
    if aug[A_LAG_TAU_FLUID_s] != 0.0:  # sensor_lag: tau dy/dt = sensed - y
        ps = p_f
        if aug[A_SERIES_R_Pa_s_per_m3] != 0.0:
            ps += aug[A_SERIES_R_Pa_s_per_m3] * q_in_m3s
        dx[X_LAG_FLUID_Pa] = (ps - x[X_LAG_FLUID_Pa]) / aug[A_LAG_TAU_FLUID_s]
    if aug[A_LAG_TAU_AIR_s] != 0.0:
        dx[X_LAG_AIR_Pa] = (pa - prm[P_P_ATM_Pa] - x[X_LAG_AIR_Pa]) / aug[A_LAG_TAU_AIR_s]
    if aug[A_LAG_TAU_DEFL_s] != 0.0:
        dx[X_LAG_DEFL_mm] = (w - x[X_LAG_DEFL_mm]) / aug[A_LAG_TAU_DEFL_s]


@njit(cache=True, inline='always')
def rhs_nominal(x: np.ndarray, spool_mV: float, q_in_m3s: float, prm: np.ndarray, aug: np.ndarray,
                dx: np.ndarray) -> None:
    """``rhs`` of w and P_a alone when no family of the right-hand side's own branches is on
    (``rhs_is_plain``): the same expressions as ``rhs``'s nominal path, so the same bits, without
    its family branches (they cost the closed loop about 5 %)."""
    w = x[X_W_mm]
    pa = x[X_PA_Pa]
    p_f = pa - prm[P_P_ATM_Pa] + elastic_pressure_Pa(w, prm, aug)
    s_sup, s_exh = valve_openings(spool_mV, prm)
    volume_and_gas_balance(w, pa, q_in_m3s - orifice_flow_m3s(p_f - prm[P_P_RES_Pa], prm, aug), s_sup, s_exh,
                           prm, aug, dx)


@njit(cache=True)
def rhs_is_plain(aug: np.ndarray) -> bool:
    """Whether ``rhs_nominal`` computes what ``rhs`` would: no family with states, no
    membrane_viscoelasticity, no trapped_air."""
    return (not aug_needs_states(aug) and aug[A_VISCO_Pa_s_per_m3] == 0.0
            and aug[A_TRAPPED_AIR_m3] == 0.0)


# ---- measurement layer (sensor-side effects; noise comes from the runner) -----------
# sensor_lag: a lagged channel reads its filter state (primed by prime_aug_states), gain/offset after it.
@njit(cache=True, inline='always')
def measured_fluid_mmHg(t_s: float, x: np.ndarray, prm: np.ndarray, aug: np.ndarray) -> float:
    if aug[A_LAG_TAU_FLUID_s] != 0.0:
        p = x[X_LAG_FLUID_Pa]
    elif aug[A_VISCO_Pa_s_per_m3] != 0.0:
        p = sensed_fluid_Pa(x, pump_flow_m3s(t_s, prm), prm, aug)
    else:
        p = fluid_pressure_Pa(x, prm, aug)
        if aug[A_SERIES_R_Pa_s_per_m3] != 0.0:
            p += aug[A_SERIES_R_Pa_s_per_m3] * pump_flow_m3s(t_s, prm)
    return (1.0 + aug[A_GAIN_REL_FLUID]) * p / MMHG + aug[A_OFFSET_FLUID_mmHg]


@njit(cache=True, inline='always')
def measured_air_mmHg(x: np.ndarray, prm: np.ndarray, aug: np.ndarray) -> float:
    if aug[A_LAG_TAU_AIR_s] != 0.0:
        return (1.0 + aug[A_GAIN_REL_AIR]) * x[X_LAG_AIR_Pa] / MMHG + aug[A_OFFSET_AIR_mmHg]
    return (1.0 + aug[A_GAIN_REL_AIR]) * (x[X_PA_Pa] - prm[P_P_ATM_Pa]) / MMHG + aug[A_OFFSET_AIR_mmHg]


@njit(cache=True, inline='always')
def measured_w_mm(x: np.ndarray, aug: np.ndarray) -> float:
    if aug[A_LAG_TAU_DEFL_s] != 0.0:
        return (1.0 + aug[A_GAIN_REL_DEFL]) * x[X_LAG_DEFL_mm] + aug[A_OFFSET_DEFL_mm]
    return (1.0 + aug[A_GAIN_REL_DEFL]) * x[X_W_mm] + aug[A_OFFSET_DEFL_mm]


@njit(cache=True)
def aug_needs_states(aug: np.ndarray) -> bool:
    """Whether a family with its own states (or command history) is on."""
    return (aug[A_INERTANCE_Pa_s2_per_m3] != 0.0 or aug[A_LAG_TAU_FLUID_s] != 0.0 or aug[A_LAG_TAU_AIR_s] != 0.0
            or aug[A_LAG_TAU_DEFL_s] != 0.0 or aug[A_VALVE_BACKLASH_mV] != 0.0 or aug[A_PNEU_DELAY_s] != 0.0)


@njit(cache=True)
def prime_aug_states(t_s: float, x: np.ndarray, u_mV: float, prm: np.ndarray, aug: np.ndarray) -> None:
    """Start the family states from the plant state (once: ``x[X_AUG_READY]``): the outlet flow at its
    quasi-static value, the sensor filters settled on the current readings, the valve's play and the
    line's command history at ``u_mV``. Does nothing when no family with states is on."""
    if x[X_AUG_READY] != 0.0 or not aug_needs_states(aug):
        return
    q_in = pump_flow_m3s(t_s, prm)
    p_el = fluid_pressure_Pa(x, prm, aug)
    if aug[A_INERTANCE_Pa_s2_per_m3] != 0.0:
        x[X_QOUT_m3s] = quasi_static_outflow_m3s(p_el, q_in, prm, aug)
    x[X_LAG_FLUID_Pa] = sensed_fluid_Pa(x, q_in, prm, aug)
    x[X_LAG_AIR_Pa] = x[X_PA_Pa] - prm[P_P_ATM_Pa]
    x[X_LAG_DEFL_mm] = x[X_W_mm]
    x[X_BACKLASH_mV] = u_mV
    for j in range(N_UHIST):
        x[X_UHIST0 + j] = u_mV
    x[X_AUG_READY] = 1.0


# ---- integrator ------------------------------------------------------------------
@njit(cache=True, inline='always')
def spool_at(u_mV: float, us0_mV: float, dt_s: float, tau_s: float) -> float:
    if tau_s <= 0.0:
        return u_mV
    return u_mV + (us0_mV - u_mV) * math.exp(-dt_s / tau_s)


@njit(cache=True, inline='always')
def _rk4_plain(t_s: float, h_s: float, x: np.ndarray, k1: np.ndarray, us_mid: float, us1: float, q_mid: float,
               q1: float, prm: np.ndarray, aug: np.ndarray, work: np.ndarray, out: np.ndarray) -> None:
    """``rk4_step`` of w and P_a through ``rhs_nominal``: the loops have a constant length, so they
    unroll (a variable length cost the closed loop about 10 %)."""
    k2, k3, k4, xt = work[1], work[2], work[3], work[4]
    hh = 0.5 * h_s
    for i in range(X_AUG0):
        xt[i] = x[i] + hh * k1[i]
    rhs_nominal(xt, us_mid, q_mid, prm, aug, k2)
    for i in range(X_AUG0):
        xt[i] = x[i] + hh * k2[i]
    rhs_nominal(xt, us_mid, q_mid, prm, aug, k3)
    for i in range(X_AUG0):
        xt[i] = x[i] + h_s * k3[i]
    rhs_nominal(xt, us1, q1, prm, aug, k4)
    for i in range(X_AUG0):
        out[i] = x[i] + h_s / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def rk4_step(t_s: float, h_s: float, x: np.ndarray, k1: np.ndarray, us_mid: float, us1: float, q_mid: float,
             q1: float, prm: np.ndarray, aug: np.ndarray, work: np.ndarray, out: np.ndarray, plain: bool) -> None:
    """One RK4 step of length ``h_s`` from ``x`` (whose derivative ``k1`` is given) into ``out``.

    Spool position and pump flow are given at the mid and end stage times. Only the integrated
    states are written (w and P_a when ``plain``, ``rhs_is_plain``, else all ``N_INTEGRATED``);
    the rest of ``out`` is left as it was, since nothing downstream of a step reads them from it.
    """
    if plain:
        _rk4_plain(t_s, h_s, x, k1, us_mid, us1, q_mid, q1, prm, aug, work, out)
        return
    k2, k3, k4, xt = work[1], work[2], work[3], work[4]
    hh = 0.5 * h_s
    for i in range(N_INTEGRATED):
        xt[i] = x[i] + hh * k1[i]
    rhs(t_s + hh, xt, us_mid, q_mid, prm, aug, k2)
    for i in range(N_INTEGRATED):
        xt[i] = x[i] + hh * k2[i]
    rhs(t_s + hh, xt, us_mid, q_mid, prm, aug, k3)
    for i in range(N_INTEGRATED):
        xt[i] = x[i] + h_s * k3[i]
    rhs(t_s + h_s, xt, us1, q1, prm, aug, k4)
    for i in range(N_INTEGRATED):
        out[i] = x[i] + h_s / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def log_sample(t_s: float, x: np.ndarray, u_mV: float, prm: np.ndarray, aug: np.ndarray,
               row: np.ndarray) -> None:
    row[L_T_s] = t_s
    row[L_P_FLUID_mmHg] = measured_fluid_mmHg(t_s, x, prm, aug)
    row[L_P_AIR_mmHg] = measured_air_mmHg(x, prm, aug)
    row[L_W_mm] = measured_w_mm(x, aug)
    row[L_Q_IN_Lmin] = pump_flow_m3s(t_s, prm) * LMIN_PER_M3S
    row[L_U_mV] = u_mV
    row[L_SPOOL_mV] = x[X_SPOOL_mV]
    if aug[A_INERTANCE_Pa_s2_per_m3] != 0.0 or aug[A_VISCO_Pa_s_per_m3] != 0.0:
        row[L_Q_OUT_Lmin] = outflow_m3s(fluid_pressure_Pa(x, prm, aug), pump_flow_m3s(t_s, prm), x, prm,
                                        aug) * LMIN_PER_M3S
    else:
        row[L_Q_OUT_Lmin] = orifice_flow_m3s(fluid_pressure_Pa(x, prm, aug) - prm[P_P_RES_Pa], prm,
                                             aug) * LMIN_PER_M3S
    row[L_V_mL] = volume_coordinate_mL(x[X_W_mm], prm)


@njit(cache=True)
def _insert_sorted(brk: np.ndarray, n: int, t: float) -> int:
    i = n
    while i > 0 and brk[i - 1] > t:
        brk[i] = brk[i - 1]
        i -= 1
    brk[i] = t
    return n + 1


@njit(cache=True)
def _pump_breaks(t0: float, t1: float, prm: np.ndarray, brk: np.ndarray, n: int) -> int:
    """Insert the pump's kinks (systole start and end) strictly inside ``(t0, t1)``."""
    t_sw = prm[P_PUMP_T_SWITCH_s]
    for which in range(2):
        if which == 0:
            lo, hi = t0, min(t1, t_sw)
            period, ts, tb = prm[P_PUMP_PERIOD_s], prm[P_PUMP_TS_s], prm[P_PUMP_T0_s]
        else:
            if t_sw >= t1:
                break
            lo, hi = max(t0, t_sw), t1
            period, ts, tb = prm[P_PUMP_NEXT_PERIOD_s], prm[P_PUMP_NEXT_TS_s], t_sw
            if t_sw > t0:
                n = _insert_sorted(brk, n, t_sw)
        if hi <= lo:
            continue
        k = math.floor((lo - tb) / period)
        while True:
            start = tb + k * period
            if start >= hi:
                break
            for tk in (start, start + ts):
                if lo < tk < hi and tk - t0 > 1e-12 and t1 - tk > 1e-12:
                    n = _insert_sorted(brk, n, tk)
            k += 1
    return n


@njit(cache=True)
def invalidate_derivative(work: np.ndarray) -> None:
    work[W_FLAGS, 0] = 0.0


@njit(cache=True)
def advance_tick(t0_s: float, tick_s: float, n_sub: int, x: np.ndarray, u_mV: float, prm: np.ndarray,
                 aug: np.ndarray, work: np.ndarray, brk: np.ndarray, log_t: np.ndarray, log_pos: np.ndarray,
                 log_out: np.ndarray) -> None:
    """Advance ``x`` in place over one tick ``[t0, t0 + tick)`` with the command ``u`` held (``_advance``).

    valve_hysteresis (backlash ``b``): the spool follows the command through a play of width ``b``,
    ``u_b = clamp(u_b, u - b/2, u + b/2)`` per tick (the command is piecewise constant, so this is
    exact). pneumatic_line (delay ``T_d = n tick + f``): the valve acts on the chamber ``T_d`` late,
    so the spool follows the (backlashed) command of tick ``k - n - 1`` for ``f`` and that of
    tick ``k - n`` for the rest of the tick (the tick is cut at ``t0 + f``). The logger records the
    command as sent.
    """
    h_max = tick_s / n_sub
    if x[X_AUG_READY] == 0.0 and aug_needs_states(aug):
        prime_aug_states(t0_s, x, u_mV, prm, aug)
    if aug[A_VALVE_BACKLASH_mV] == 0.0 and aug[A_PNEU_DELAY_s] == 0.0:
        _advance(t0_s, tick_s, h_max, x, u_mV, u_mV, prm, aug, work, brk, log_t, log_pos, log_out)
        return
    u_v = u_mV
    if aug[A_VALVE_BACKLASH_mV] != 0.0:
        half = 0.5 * aug[A_VALVE_BACKLASH_mV]
        u_v = min(max(x[X_BACKLASH_mV], u_mV - half), u_mV + half)
        x[X_BACKLASH_mV] = u_v
    if aug[A_PNEU_DELAY_s] == 0.0:
        _advance(t0_s, tick_s, h_max, x, u_v, u_mV, prm, aug, work, brk, log_t, log_pos, log_out)
        return
    nd = aug[A_PNEU_DELAY_s] / tick_s
    n_d = min(int(math.floor(nd)), N_UHIST - 1)
    f = min(max(nd - n_d, 0.0), 1.0) * tick_s
    u_a = x[X_UHIST0 + n_d]  # command of tick k - n_d - 1
    u_b = u_v if n_d == 0 else x[X_UHIST0 + n_d - 1]  # of tick k - n_d
    for j in range(N_UHIST - 1, 0, -1):
        x[X_UHIST0 + j] = x[X_UHIST0 + j - 1]
    x[X_UHIST0] = u_v
    if f <= 1e-12:
        _advance(t0_s, tick_s, h_max, x, u_b, u_mV, prm, aug, work, brk, log_t, log_pos, log_out)
    elif f >= tick_s - 1e-12:
        _advance(t0_s, tick_s, h_max, x, u_a, u_mV, prm, aug, work, brk, log_t, log_pos, log_out)
    else:
        _advance(t0_s, f, h_max, x, u_a, u_mV, prm, aug, work, brk, log_t, log_pos, log_out)
        _advance(t0_s + f, tick_s - f, h_max, x, u_b, u_mV, prm, aug, work, brk, log_t, log_pos, log_out)


@njit(cache=True)
def _advance(t0_s: float, tick_s: float, h_max: float, x: np.ndarray, u_mV: float, u_log_mV: float,
             prm: np.ndarray, aug: np.ndarray, work: np.ndarray, brk: np.ndarray, log_t: np.ndarray,
             log_pos: np.ndarray, log_out: np.ndarray) -> None:
    """Advance ``x`` in place over ``[t0, t0 + tick)`` with the spool's command ``u`` held.

    The tick is cut at the instants where the right-hand side has a kink -- the
    spool crossing a dead-band edge (known analytically) and the pump's systole
    start and end -- and each smooth piece gets equal RK4 steps no longer than
    ``tick/n_sub``, so RK4 keeps its order. Logger instants ``log_t[log_pos[0]:]``
    inside the tick are sampled by side steps into ``log_out`` rows.
    """
    if t0_s >= prm[P_PUMP_T_SWITCH_s]:
        promote_pump_setting(prm)
        work[W_FLAGS, 0] = 0.0
    us0 = x[X_SPOOL_mV]
    tau = prm[P_SPOOL_TAU_s]
    inv_tau = 1.0 / tau if tau > 0.0 else 0.0
    du = us0 - u_mV
    t_end = t0_s + tick_s
    nb = 0
    if tau > 0.0:
        for edge in (prm[P_DB_LO_mV], prm[P_DB_HI_mV]):
            if (us0 - edge) * (u_mV - edge) < 0.0:
                dt = -tau * math.log((edge - u_mV) / du)
                if 1e-12 < dt < tick_s - 1e-12:
                    nb = _insert_sorted(brk, nb, t0_s + dt)
    nb = _pump_breaks(t0_s, t_end, prm, brk, nb)
    brk[nb] = t_end
    nb += 1
    plain = rhs_is_plain(aug)
    k1 = work[W_K1]
    fnew = work[W_FNEW]
    xs = work[W_XNEW]
    side = work[W_SIDE]
    if work[W_FLAGS, 0] == 0.0:
        if plain:
            rhs_nominal(x, us0, pump_flow_m3s(t0_s, prm), prm, aug, k1)
        else:
            rhs(t0_s, x, us0, pump_flow_m3s(t0_s, prm), prm, aug, k1)
    ta = t0_s
    for ib in range(nb):
        tb = brk[ib]
        if tb - ta <= 1e-13:
            continue
        n = max(1, int(math.ceil((tb - ta) / h_max - 1e-9)))
        h = (tb - ta) / n
        q_amp, q_om, q_tb = pump_piece(0.5 * (ta + tb), prm)
        if tau > 0.0:
            e_a = math.exp(-(ta - t0_s) * inv_tau)
            e_half = math.exp(-0.5 * h * inv_tau)
        else:
            e_a = 0.0
            e_half = 0.0
        for k in range(n):
            ts = ta + k * h
            tn = tb if k == n - 1 else ts + h
            e_b = e_a * e_half * e_half
            # CHOICE: the mid-stage spool value is the one that makes RK4's Simpson weights
            # integrate the exponential spool motion exactly, (E0 + 4 Em* + E1) h/6 = tau (E0 - E1):
            # the valve flow is linear in the spool within a piece, so its time integral is exact
            # for a fixed air pressure; for smooth forcing Em* = Em + O(h^4), RK4's order is kept.
            if tau > 0.0:
                e_m = (6.0 * tau * (e_a - e_b) / (tn - ts) - e_a - e_b) * 0.25
            else:
                e_m = 0.0
            usm = u_mV + du * e_m
            usb = u_mV + du * e_b
            if q_amp > 0.0:
                qm = q_amp * math.sin(q_om * (ts + 0.5 * (tn - ts) - q_tb))
                qb = q_amp * math.sin(q_om * (tn - q_tb))
            else:
                qm = 0.0
                qb = 0.0
            rk4_step(ts, tn - ts, x, k1, usm, usb, qm, qb, prm, aug, work, xs, plain)
            if plain:
                rhs_nominal(xs, usb, qb, prm, aug, fnew)
            else:
                rhs(tn, xs, usb, qb, prm, aug, fnew)
            while log_pos[0] < log_t.shape[0] and log_t[log_pos[0]] < tn:
                tl = log_t[log_pos[0]]
                dt = tl - ts
                e_l = math.exp(-(tl - t0_s) * inv_tau) if tau > 0.0 else 0.0
                if dt <= 0.0:
                    for i in range(NX):
                        side[i] = x[i]
                else:  # a side step of the same scheme to the logger instant
                    e_ml = (6.0 * tau * (e_a - e_l) / dt - e_a - e_l) * 0.25 if tau > 0.0 else 0.0
                    if q_amp > 0.0:
                        qml = q_amp * math.sin(q_om * (ts + 0.5 * dt - q_tb))
                        ql = q_amp * math.sin(q_om * (tl - q_tb))
                    else:
                        qml = 0.0
                        ql = 0.0
                    rk4_step(ts, dt, x, k1, u_mV + du * e_ml, u_mV + du * e_l, qml, ql, prm, aug, work, side,
                             plain)
                side[X_SPOOL_mV] = u_mV + du * e_l
                log_sample(tl, side, u_log_mV, prm, aug, log_out[log_pos[0]])
                log_pos[0] += 1
            if plain:
                for i in range(X_AUG0):
                    x[i] = xs[i]
                    k1[i] = fnew[i]
            else:
                for i in range(N_INTEGRATED):
                    x[i] = xs[i]
                    k1[i] = fnew[i]
            e_a = e_b
        ta = tb
    x[X_SPOOL_mV] = spool_at(u_mV, us0, tick_s, tau)
    work[W_FLAGS, 0] = 1.0  # k1 now holds the derivative at t_end, valid for the next tick


def new_breaks() -> np.ndarray:
    """Scratch for ``advance_tick``'s break instants (a tick holds at most a handful)."""
    return np.zeros(64, dtype=np.float64)


def new_work() -> np.ndarray:
    """Scratch rows for the integrator (stages, new state, interpolant, carried derivative, flags)."""
    return np.zeros((N_WORK, NX), dtype=np.float64)


def initial_state(w_mm: float, p_air_gauge_mmHg: float, spool_mV: float, prm: np.ndarray) -> np.ndarray:
    """A state vector from a deflection, an air gauge pressure and a spool position."""
    x = np.zeros(NX, dtype=np.float64)
    x[X_W_mm] = w_mm
    x[X_PA_Pa] = prm[P_P_ATM_Pa] + p_air_gauge_mmHg * MMHG
    x[X_SPOOL_mV] = spool_mV
    return x
