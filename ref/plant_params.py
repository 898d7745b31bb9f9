"""The nominal plant's parameters packed into float64 arrays for numba, with index constants.

Holds: ``pack_plant(bench)`` (the ONE place bench numbers become the plant's
SI-unit parameter vector ``prm``), the augmentation vector ``aug`` (one slot per
left-out physics term of ``shared/effects.md``; all zero in the nominal model)
and their documented index constants.

Never: holds a bench number itself (everything comes from ``ref.bench_params``
and the membrane model), or computes dynamics.

Units inside the plant kernel are SI (Pa, m^3, m^3/s, kg, s, K) except the
membrane deflection, which stays in mm because the volume polynomial of
``ref.membrane`` is written in mm; pressures are absolute where they feed the
gas law and valve, gauge where the loop uses them (``P_f``, orifice, sensors).

How an effect family plugs in (issue 6): (1) it owns one or more ``A_*`` slots
below (units in the name, 0 = nominal); (2) its physics is a term in one of the
named term functions of ``ref/plant.py`` (``elastic_pressure_Pa``,
``orifice_flow_m3s``, ``air_mass_flow_kg_s``, ``gas_dp_dt``, ``measured_*``)
which read that slot and reduce exactly to the nominal term at 0; (3) a family
that needs a state uses one of the spare state slots ``X_AUG0..`` of
``ref/plant.py`` (derivative 0 in the nominal model). Slots listed in
``RESERVED_SLOTS`` would have their parameter plumbing but no physics yet:
``check_aug`` refuses a non-zero value there instead of silently ignoring it
(empty since all fifteen families have physics). Two families act outside the
right-hand side: the valve's backlash and transport delay act on the command
the spool follows (``ref.plant.advance_tick``), channel skew on the logger's
sampling instants (``ref.closed_loop.run_closed_loop``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


from ref.bench_params import (BENCH, Bench, LMIN_PER_M3S, ML_PER_M3, PA_PER_MMHG, PA_PER_PSI,
                              R_AIR_J_PER_KG_K)

# ---- prm: nominal parameters -------------------------------------------------
# loop / pump (pump slots describe the beat in progress and a pending setting)
P_RHO_kg_m3 = 0
P_A_ORIF_m2 = 1
P_P_RES_Pa = 2
P_PUMP_PERIOD_s = 3
P_PUMP_TS_s = 4  # systole duration
P_PUMP_SV_m3 = 5
P_PUMP_T0_s = 6  # a beat start of the current setting
P_PUMP_NEXT_PERIOD_s = 7
P_PUMP_NEXT_TS_s = 8
P_PUMP_NEXT_SV_m3 = 9
P_PUMP_T_SWITCH_s = 10  # the next setting takes over (a beat start) at this time; inf = none
# membrane: Vm(w) = c1 w + c3 w^3 + c5 w^5 in m^3, w in mm
P_VM_C1 = 11
P_VM_C3 = 12
P_VM_C5 = 13
P_K_EL_Pa_per_mm = 14  # k*w/A0 per mm of w
P_VM_ZERO_m3 = 15  # Vm(-50.8 mm): V = Vm - this
# air chamber
P_VA0_m3 = 16
P_T_K = 17
P_R_AIR = 18
P_P_ATM_Pa = 19
P_RELIEF_OPEN_Pa = 20  # gauge
P_RELIEF_SPAN_Pa = 21  # CHOICE: fully open this far above the opening pressure
P_RELIEF_C = 22  # sonic conductance at full relief opening, m^3/(s Pa)
P_VA_MIN_m3 = 23  # guard: the gas volume never goes below this
# valve
P_DB_LO_mV = 24
P_DB_HI_mV = 25
P_U_MAX_mV = 26
P_SPOOL_TAU_s = 27
P_VALVE_C = 28
P_VALVE_B = 29
P_RHO0 = 30
P_T0_K = 31
P_SUPPLY_Pa = 32  # absolute
P_EXHAUST_Pa = 33  # absolute
# sensors: phys -> volts = V_LO + (x - PHYS_LO) * V_PER_UNIT, then rails, then ADC
P_SF_PHYS_LO = 34
P_SF_V_LO = 35
P_SF_V_PER_UNIT = 36  # fluid, per mmHg
P_SA_PHYS_LO = 37
P_SA_V_LO = 38
P_SA_V_PER_UNIT = 39  # air, per mmHg
P_SW_PHYS_LO = 40
P_SW_V_LO = 41
P_SW_V_PER_UNIT = 42  # deflection, per mm
P_RAIL_LO_V = 43
P_RAIL_HI_V = 44
P_ADC_VREF_V = 45
P_ADC_CODES = 46  # 1024
P_DAC_CODES = 47  # 4096
P_DAC_FS_mV = 48
P_TICK_s = 49
# derived (kept in step with their sources by pack_plant / set_orifice_area)
P_ORIF_K = 50  # rho / (2 A_eq^2), Pa s^2/m^6
P_VALVE_K = 51  # rho0 * sqrt(T0/T): ISO 6358 mass flow per (C s p_up phi)
P_ORIF_INV_K = 52  # 1 / P_ORIF_K
P_INV_1MB = 53  # 1 / (1 - b)
P_INV_SUP_SPAN = 54  # 1 / (u_max - dead-band high edge), per mV
P_INV_EXH_SPAN = 55  # 1 / dead-band low edge, per mV
P_RT = 56  # R T of the chamber air
N_PRM = 57

# ---- aug: augmentation slots (effects.md families), 0 = nominal -----------------
A_ELASTIC_K3_Pa_per_mm3 = 0  # membrane_nonlinear_elasticity: extra elastic pressure k3*w^3
A_GAS_N_MINUS_1 = 1  # gas_polytropic: polytropic index n = 1 + this
A_AIR_LEAK_C = 2  # air_leak: sonic conductance to atmosphere, m^3/(s Pa)
A_EXHAUST_C_REL = 3  # valve_asymmetry: exhaust conductance * (1 + this)
A_ORIF_LAMINAR_Pa_s_per_m3 = 4  # orifice_law: linear term, dP = R_lin Q + rho/(2A^2) Q|Q|
A_SERIES_R_Pa_s_per_m3 = 5  # series_resistance: the fluid tap reads P_f + R_s * Q_in
A_SUPPLY_DROOP_REL = 6  # supply_droop: supply gauge pressure * (1 - this * supply opening)
A_GAIN_REL_FLUID = 7  # sensor_gain_offset: reading = (1 + gain) * x + offset
A_GAIN_REL_AIR = 8
A_GAIN_REL_DEFL = 9
A_OFFSET_FLUID_mmHg = 10
A_OFFSET_AIR_mmHg = 11
A_OFFSET_DEFL_mm = 12
A_VISCO_Pa_s_per_m3 = 13  # membrane_viscoelasticity: P_f - P_a gains R_v * dVm/dt (latex damping)
A_INERTANCE_Pa_s2_per_m3 = 14  # fluid_inertance: outlet-line inertance L, P_f - P_res - dP_orif(Q) = L dQ_out/dt
A_TRAPPED_AIR_m3 = 15  # trapped_air: bubble volume at atmospheric pressure in the hydraulic compartment
A_PNEU_DELAY_s = 16  # pneumatic_line: transport delay of the valve's action on the chamber
A_PNEU_DEAD_m3 = 17  # pneumatic_line dead volume: added to the gas volume
A_VALVE_BACKLASH_mV = 18  # valve_hysteresis: total backlash (play) width of the spool's command, mV
A_LAG_TAU_FLUID_s = 19  # sensor_lag: first-order low-pass of the sensed channel (time constant)
A_LAG_TAU_AIR_s = 20
A_LAG_TAU_DEFL_s = 21
A_SKEW_FLUID_s = 22  # channel_skew, logger side: the channel is sampled this much after the logger instant
A_SKEW_AIR_s = 23
A_SKEW_DEFL_s = 24
N_AUG = 32

AUG_NAMES: dict[str, int] = {k: v for k, v in globals().items() if k.startswith("A_") and isinstance(v, int)}
# Every slot of effects.md's families now has physics (issue 6); kept for check_aug's contract.
RESERVED_SLOTS: tuple[int, ...] = ()
# A negative value here has no physical meaning (an anti-damper, negative mass or bubble, a lead, ...).
NON_NEGATIVE_SLOTS: tuple[int, ...] = (A_VISCO_Pa_s_per_m3, A_INERTANCE_Pa_s2_per_m3, A_TRAPPED_AIR_m3,
                                       A_PNEU_DELAY_s, A_VALVE_BACKLASH_mV, A_LAG_TAU_FLUID_s,
                                       A_LAG_TAU_AIR_s, A_LAG_TAU_DEFL_s)


def membrane_poly_m3(bench: Bench = BENCH) -> tuple[float, float, float]:
    """``(c1, c3, c5)`` of ``Vm(w) = c1 w + c3 w^3 + c5 w^5`` in m^3 per mm^k (odd quintic)."""
    from ref.membrane import volume_poly_coeffs

    c = np.asarray(volume_poly_coeffs(bench.membrane), dtype=float)
    if c.shape != (6,) or c[0] != 0.0 or c[2] != 0.0 or c[4] != 0.0:
        raise ValueError(f"expected an odd quintic from ref.membrane.volume_poly_coeffs, got {c}")
    return c[1] / ML_PER_M3, c[3] / ML_PER_M3, c[5] / ML_PER_M3


def pack_plant(bench: Bench = BENCH) -> np.ndarray:
    """The plant's parameter vector (SI units) from a bench description."""
    lp, mb, air, vv, cv = bench.loop, bench.membrane, bench.air, bench.valve, bench.converters
    p = np.zeros(N_PRM, dtype=np.float64)
    p[P_RHO_kg_m3] = lp.fluid_density_kg_m3
    p[P_A_ORIF_m2] = lp.orifice_area_m2
    p[P_P_RES_Pa] = lp.p_reservoir_mmHg * PA_PER_MMHG
    p[P_PUMP_PERIOD_s] = lp.beat_period_s
    p[P_PUMP_TS_s] = lp.systole_s
    p[P_PUMP_SV_m3] = lp.stroke_volume_mL / ML_PER_M3
    p[P_PUMP_T0_s] = 0.0
    p[P_PUMP_NEXT_PERIOD_s] = lp.beat_period_s
    p[P_PUMP_NEXT_TS_s] = lp.systole_s
    p[P_PUMP_NEXT_SV_m3] = lp.stroke_volume_mL / ML_PER_M3
    p[P_PUMP_T_SWITCH_s] = math.inf
    c1, c3, c5 = membrane_poly_m3(bench)
    p[P_VM_C1], p[P_VM_C3], p[P_VM_C5] = c1, c3, c5
    a0_m2 = c1 * 1e3  # dVm/dw at 0: m^3/mm -> m^3/m
    p[P_K_EL_Pa_per_mm] = mb.spring_N_per_m * 1e-3 / a0_m2
    wz = mb.w_zero_volume_mm
    p[P_VM_ZERO_m3] = c1 * wz + c3 * wz**3 + c5 * wz**5
    p[P_VA0_m3] = air.v_air0_mL / ML_PER_M3
    p[P_T_K] = air.temperature_K
    p[P_R_AIR] = R_AIR_J_PER_KG_K
    p[P_P_ATM_Pa] = vv.exhaust_Pa_abs
    p[P_RELIEF_OPEN_Pa] = air.relief_opens_psi * PA_PER_PSI
    # CHOICE: the relief valve is proportional: closed below 7 psi, fully open 0.5 psi
    # above it, with the proportional valve's full-opening conductance. Only the
    # opening pressure is on the bench sheet; the span keeps the model Lipschitz.
    p[P_RELIEF_SPAN_Pa] = 0.5 * PA_PER_PSI
    p[P_RELIEF_C] = vv.sonic_conductance_m3_per_s_Pa
    p[P_VA_MIN_m3] = 0.01 * p[P_VA0_m3]
    p[P_DB_LO_mV] = vv.deadband_lo_mV
    p[P_DB_HI_mV] = vv.deadband_hi_mV
    p[P_U_MAX_mV] = vv.u_max_mV
    p[P_SPOOL_TAU_s] = vv.spool_tau_s
    p[P_VALVE_C] = vv.sonic_conductance_m3_per_s_Pa
    p[P_VALVE_B] = vv.critical_pressure_ratio
    p[P_RHO0] = vv.rho0_kg_m3
    p[P_T0_K] = vv.T0_K
    p[P_SUPPLY_Pa] = vv.supply_psi_gauge * PA_PER_PSI + vv.exhaust_Pa_abs
    p[P_EXHAUST_Pa] = vv.exhaust_Pa_abs
    for base, ch in ((P_SF_PHYS_LO, cv.fluid), (P_SA_PHYS_LO, cv.air), (P_SW_PHYS_LO, cv.deflection)):
        p[base], p[base + 1], p[base + 2] = ch.phys_lo, ch.volts_lo, ch.volts_per_unit
    p[P_RAIL_LO_V] = cv.rail_lo_V
    p[P_RAIL_HI_V] = cv.rail_hi_V
    p[P_ADC_VREF_V] = cv.adc_vref_V
    p[P_ADC_CODES] = float(cv.adc_codes)
    p[P_DAC_CODES] = float(cv.dac_codes)
    p[P_DAC_FS_mV] = cv.dac_full_scale_mV
    p[P_TICK_s] = bench.controller.ts_s
    set_orifice_area(p, p[P_A_ORIF_m2])
    p[P_VALVE_K] = vv.rho0_kg_m3 * math.sqrt(vv.T0_K / air.temperature_K)
    p[P_INV_1MB] = 1.0 / (1.0 - vv.critical_pressure_ratio)
    p[P_INV_SUP_SPAN] = 1.0 / (vv.u_max_mV - vv.deadband_hi_mV)
    p[P_INV_EXH_SPAN] = 1.0 / vv.deadband_lo_mV
    p[P_RT] = R_AIR_J_PER_KG_K * air.temperature_K
    return p


@njit(cache=True)
def set_orifice_area(p: np.ndarray, area_m2: float) -> None:
    """Change the peripheral resistance's equivalent area (and its derived constant)."""
    p[P_A_ORIF_m2] = area_m2
    p[P_ORIF_K] = p[P_RHO_kg_m3] / (2.0 * area_m2 * area_m2)
    p[P_ORIF_INV_K] = 1.0 / p[P_ORIF_K]


def nominal_aug() -> np.ndarray:
    """The augmentation vector of the nominal model: every term off."""
    return np.zeros(N_AUG, dtype=np.float64)


def check_aug(aug: np.ndarray) -> np.ndarray:
    """Validate an augmentation vector: right length, finite, no value in a reserved slot."""
    a = np.asarray(aug, dtype=np.float64)
    if a.shape != (N_AUG,) or not np.all(np.isfinite(a)):
        raise ValueError(f"augmentation vector must be {N_AUG} finite floats, got shape {a.shape}")
    names = {v: k for k, v in AUG_NAMES.items()}
    for i in RESERVED_SLOTS:
        if a[i] != 0.0:
            raise NotImplementedError(f"augmentation slot {names[i]} is reserved (physics not implemented yet)")
    for i in NON_NEGATIVE_SLOTS:
        if a[i] < 0.0:
            raise ValueError(f"augmentation slot {names[i]} must be >= 0, got {a[i]}")
    return a


# Unit helpers used by the runners (SI -> the recording's units).
def pa_to_mmHg(p_Pa: float) -> float:
    return p_Pa / PA_PER_MMHG


def m3s_to_Lmin(q_m3s: float) -> float:
    return q_m3s * LMIN_PER_M3S
