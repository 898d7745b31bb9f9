"""Faults in the closed loop: the firmware (through the numba model) with the plant under injected faults.

Each scenario runs the integer model of the firmware (``ref.int_model``, bit-exact with the C; the C
shared library can be swapped in, ``controller="c"``, and tests/test_faults.py checks the two loops
are identical) as the controller of PLANT's plant (``ref.closed_loop.PlantSession``, one Python step
per 2 ms tick, so a fault can sit between the sensors and the ADC codes, in the plant, or on the host
link -- the one-kernel runner has no such hook), next to a baseline run with the same seed and no
fault. The safety properties (``PROPERTIES``) are checked on
every scenario with numbers; a property the firmware does not keep is reported as VIOLATED with the
evidence and a suggested fix -- the firmware is not changed here. The firmware's own answer to a
sensor fault is its supervision (docs/datapath.md): SENSOR_FAULT, vent on a blind air channel,
closed centre on a fluid or deflection fault, integrator held.

Fault window: on at ``T_ON_s``, off at ``T_OFF_s``, run ends at ``T_END_s`` (recovery window).

Never: changes the firmware, the model or the plant; writes files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable

import numpy as np

T_ON_s = 3.0
T_OFF_s = 5.0
T_END_s = 9.0
TICK_s = 0.002
RECOVERY_BAND_mL = 10.0  # "recovered": tracking error within the baseline's envelope + this, for the rest of the run
RECOVERY_LIMIT_s = 2.4  # two beats at 50 bpm (the paper settles within one transition beat)
V_REGION_mL = (50.0, 300.0)
WINDUP_CODES = 100.0  # integrator deviation from baseline at the clear, DAC codes (100 codes = 122 mV)
TRUE_OVER_MARGIN_mmHg = 1.0  # 3x the 0.3 mmHg rms sensor noise
REPORT_LIMIT_s = 1.0  # P5: a sensor fault reported within this

PROPERTIES: dict[str, str] = {
    "P1 vent": "Enabled and the measured air pressure at or above the 5 psi limit: the valve vents "
               "(DAC = vent code) in that same tick; and the valve vents within one tick of the TRUE air "
               f"pressure exceeding the limit by more than {1.0:g} mmHg (3x the sensor noise)",
    "P2 bounded": "The DAC code stays in 0..4095 and the integrator within +-CK_INTEG_MAX (2500 codes), always",
    "P3 region": "The true volume stays within the 50-300 mL operating region, or the controller "
                 "reports the fault (a status flag)",
    "P4 no windup": "When the fault clears the integrator is within WINDUP_CODES of the fault-free run's "
                    "(it did not wind up during the fault)",
    "P5 fault report": "A sensor that is stuck, open (ADC rail) or out of its electrical range is reported "
                       "(the SENSOR_FAULT status flag) within a second, the report ends once the sensor is "
                       "healthy again, and the fault-free run is never flagged",
    "P6 half frame": "A frame cut short changes nothing: every DAC code equals the baseline's, and the host "
                     "gets a NAK (timeout or CRC); a frame sent after it works",
    "P7 recovery": f"After the fault clears the controller tracks its set point again: the error |v_set - v| "
                   f"is back inside the fault-free run's envelope (its largest |e| + {RECOVERY_BAND_mL:g} mL) within "
                   f"{RECOVERY_LIMIT_s:g} s (two beats); or, when the fault left the plant where a sensor cannot "
                   f"measure it, the firmware still reports a sensor fault (never a silent loss of control). "
                   f"(The volume itself may take longer to rejoin the "
                   f"fault-free trajectory: the emulated compliance discharges through the peripheral resistance, "
                   f"as a real chamber would; that time is shown too.)",
}


@dataclass(frozen=True)
class Fault:
    name: str
    what: str
    kind: str  # "sensor" | "plant" | "link" | "host"
    channel: int = -1  # 0 fluid, 1 air, 2 deflection (sensor faults)
    mode: str = ""  # stuck | rail_hi | rail_lo | noise | offset | supply | surge | integ | half | half_resend
    arg: float = 0.0
    surge: bool = False  # a pump surge (over-pressure) during the same window


FAULTS: tuple[Fault, ...] = (
    Fault("stuck fluid-pressure sensor", "AN0 frozen at its code at fault onset", "sensor", 0, "stuck"),
    Fault("stuck deflection sensor", "AN2 frozen at its code at fault onset", "sensor", 2, "stuck"),
    Fault("open circuit, fluid, rail high", "AN0 reads 1023", "sensor", 0, "rail_hi"),
    Fault("open circuit, fluid, rail low", "AN0 reads 0", "sensor", 0, "rail_lo"),
    Fault("open circuit, air, rail high", "AN1 reads 1023", "sensor", 1, "rail_hi"),
    Fault("open circuit, air, rail low", "AN1 reads 0", "sensor", 1, "rail_lo"),
    Fault("open circuit, deflection, rail high", "AN2 reads 1023", "sensor", 2, "rail_hi"),
    Fault("open circuit, deflection, rail low", "AN2 reads 0", "sensor", 2, "rail_lo"),
    Fault("noise burst", "all three channels + Gaussian 40 codes rms", "sensor", -1, "noise", 40.0),
    Fault("displacement sensor out of range", "the membrane beyond the laser's measuring range: AN2 reads "
          "+600 codes (about +60 mm), pinned at the range end (1023)", "sensor", 2, "beyond", 600.0),
    Fault("displacement sensor offset, in range", "AN2 reading +300 codes (about +30 mm: a knocked laser "
          "mount), still inside the laser's range", "sensor", 2, "offset", 300.0),
    Fault("over-pressure", "pump surge to 90 bpm, 120 mL stroke (from the next beat start): fluid and air "
          "pressure above 5 psi",
          "plant", -1, "surge"),
    Fault("outflow occluded", "peripheral orifice 0.0228 -> 0.003 in^2 (a clamped outflow line)", "plant", -1,
          "occlude", 0.003),
    Fault("integrator set to its limit", "host sets the integrator to +2500 codes (valve pushed towards the "
          "25 psi supply)", "host", -1, "integ"),
    Fault("air sensor open (rail low) during over-pressure", "AN1 reads 0 while a pump surge (90 bpm, "
          "120 mL) drives the pressures above 5 psi", "sensor", 1, "rail_lo", surge=True),
    Fault("supply pressure lost", "valve supply at atmosphere for the fault window", "plant", -1, "supply"),
    Fault("host link dropped mid-frame", "first 3 bytes of a SET_CURVE, then silence", "link", -1, "half"),
    Fault("host link dropped mid-frame, host resends", "first 3 bytes of a SET_CURVE, then a whole new "
          "frame at once", "link", -1, "half_resend"),
)
SENSOR_FAULT_MODES = ("stuck", "rail_hi", "rail_lo", "beyond")  # what P5 asks to be reported


@dataclass
class Trace:
    t_s: np.ndarray
    adc_seen: np.ndarray  # [n, 3] what the firmware got
    dac: np.ndarray
    flags: np.ndarray
    integ_q12_19: np.ndarray
    p_air_q9_6: np.ndarray
    e_q9_6: np.ndarray  # the firmware's tracking error v_set - v
    fault: np.ndarray  # the firmware's CK_FAULT_* byte
    v_true_mL: np.ndarray
    p_air_true_mmHg: np.ndarray
    replies: list[bytes] = field(default_factory=list)


@lru_cache(maxsize=1)
def _ids() -> dict[str, int]:
    from golden.protocol import C_IDENTIFIERS

    return {name: int(v) for name, v, _ in C_IDENTIFIERS}


@lru_cache(maxsize=1)
def constants() -> dict[str, int]:
    from ref.datapath_constants import build_constants

    return build_constants().as_dict()


def _sensor_transform(f: Fault, codes: list[int], frozen: list[int], rng: np.random.Generator) -> list[int]:
    """The ADC codes the firmware reads while sensor fault ``f`` is active."""
    out = list(codes)
    chans = range(3) if f.channel < 0 else [f.channel]
    for c in chans:
        if f.mode == "stuck":
            out[c] = frozen[c]
        elif f.mode == "rail_hi":
            out[c] = 1023
        elif f.mode == "rail_lo":
            out[c] = 0
        elif f.mode == "noise":
            out[c] = int(min(1023, max(0, round(out[c] + rng.normal(0.0, f.arg)))))
        elif f.mode in ("offset", "beyond"):
            out[c] = int(min(1023, out[c] + f.arg))
    return out


class _ModelController:
    """The numba model of the firmware, one tick at a time."""

    def __init__(self) -> None:
        from verify.model_runtime import new_model

        self.m = new_model()

    def step(self, host: bytes, a0: int, a1: int, a2: int) -> tuple[int, int, int, int, int, int, bytes]:
        """(dac, flags, integ_q12_19, p_air_q9_6, e_q9_6, fault, reply bytes) of one tick, host bytes first."""
        if host:
            self.m.rx(host)
        dac = self.m.tick(a0, a1, a2)
        return (dac, self.m.get("flags"), self.m.get("integ_q12_19"), self.m.get("p_air_q9_6"),
                self.m.get("e_q9_6"), self.m.get("fault"), self.m.pop_replies())


class _CController:
    """The host-built C firmware (golden.build.Firmware), one tick at a time, read through its record."""

    def __init__(self) -> None:
        from golden.build import Firmware

        self.fw = Firmware()

    def step(self, host: bytes, a0: int, a1: int, a2: int) -> tuple[int, int, int, int, int, int, bytes]:
        import struct

        rec = self.fw.step(a0, a1, a2, host)
        from golden.vectors import RECORD_FIXED

        dac, integ, _v, _vs, e, flags, _pf, p_air, n = struct.unpack_from("<HihhhHhhB", rec)
        return dac, flags, integ, p_air, e, self.fw.field("fault"), rec[RECORD_FIXED:RECORD_FIXED + n]


def run_scenario(fault: Fault | None, seed: int = 1, t_end_s: float = T_END_s,
                 baseline_of: Fault | None = None, controller: str = "model") -> Trace:
    """One run: the firmware enabled from t = 0 on its power-up curve (0.8 mL/mmHg, 100 mL);
    ``controller`` "model" (ref.int_model) or "c" (the C shared library, for cross-checks).
    ``fault=None`` with ``baseline_of`` = a link fault: the baseline gets the same later frames."""
    from golden import protocol as P
    from ref.bench_params import BENCH
    from ref.closed_loop import PlantSession
    from ref.host_commands import EV_ORIFICE, EV_PUMP
    from ref.plant import invalidate_derivative
    from ref.plant_params import P_EXHAUST_Pa, P_SUPPLY_Pa

    ctl = _ModelController() if controller == "model" else _CController()
    sess = PlantSession(seed=seed)
    rng = np.random.default_rng(seed + 1000)
    n = int(round(t_end_s / TICK_s))
    k_on, k_off = int(round(T_ON_s / TICK_s)), int(round(T_OFF_s / TICK_s))
    link = fault if fault is not None else baseline_of
    resend = P.encode_set_curve(1.2, 100.0)
    tr = Trace(t_s=np.arange(n) * TICK_s, adc_seen=np.zeros((n, 3), dtype=np.int64), dac=np.zeros(n, np.int64),
               flags=np.zeros(n, np.int64), integ_q12_19=np.zeros(n, np.int64), p_air_q9_6=np.zeros(n, np.int64),
               e_q9_6=np.zeros(n, np.int64), fault=np.zeros(n, np.int64), v_true_mL=np.zeros(n),
               p_air_true_mmHg=np.zeros(n))
    supply_Pa = float(sess.prm[P_SUPPLY_Pa])
    frozen: list[int] = [0, 0, 0]
    for k in range(n):
        host = P.encode_set_enable(1) if k == 0 else b""
        if fault is not None and (fault.mode == "surge" or fault.surge) and k in (k_on, k_off):
            if k == k_on:
                sess.event(EV_PUMP, 90.0, 0.3, 120.0)
            else:
                lp = BENCH.loop
                sess.event(EV_PUMP, lp.pump_rate_bpm, lp.systole_fraction, lp.stroke_volume_mL)
        if fault is not None and fault.mode == "occlude" and k in (k_on, k_off):
            sess.event(EV_ORIFICE, fault.arg if k == k_on else BENCH.loop.orifice_area_in2)
        if fault is not None and fault.mode == "supply" and k in (k_on, k_off):
            # CHOICE: no public supply event in PlantSession yet: set the parameter and drop the
            # plant's cached derivative as its own event() does.
            sess.prm[P_SUPPLY_Pa] = float(sess.prm[P_EXHAUST_Pa]) if k == k_on else supply_Pa
            invalidate_derivative(sess._work)
        if fault is not None and fault.kind == "host" and k == k_on:
            host += P.encode_set_integrator(int(constants()["CK_INTEG_MAX_Q12_19"]))
        if link is not None and link.kind == "link":
            if fault is not None and k == k_on:
                host += P.encode_set_curve(2.0, 100.0)[:3]
            if fault is not None and link.mode == "half_resend" and k == k_on + 1:
                host += resend  # its baseline: no frame at all (the cut frame eats the resend)
            if link.mode == "half" and k == k_off:
                host += resend
        codes = list(sess.sense())
        if k == k_on:
            frozen = list(codes)
        if fault is not None and fault.kind == "sensor" and k_on <= k < k_off:
            codes = _sensor_transform(fault, codes, frozen, rng)
        (dac, tr.flags[k], tr.integ_q12_19[k], tr.p_air_q9_6[k], tr.e_q9_6[k], tr.fault[k],
         replies) = ctl.step(host, *codes)
        tr.replies.append(replies)
        truth = sess.truth()
        tr.adc_seen[k] = codes
        tr.dac[k] = dac
        tr.v_true_mL[k] = truth["v_mL"]
        tr.p_air_true_mmHg[k] = truth["p_air_mmHg"]
        sess.advance(dac * 5000.0 / 4096.0)
    return tr


@dataclass
class Outcome:
    fault: str
    prop: str
    kept: bool | None  # None: not applicable
    figures: str
    fix: str = ""

    def __post_init__(self) -> None:
        if self.kept is not None:
            self.kept = bool(self.kept)  # numpy bools from the checks


def _flag(name: str) -> int:
    return _ids()[f"CK_FLAG_{name}"]


def _channel_fault_bits(channel: int) -> int:
    """The CK_FAULT_* bits (range and frozen) of one ADC channel."""
    from golden import protocol as P

    return ((P.FAULT_RANGE_FLUID | P.FAULT_STUCK_FLUID), (P.FAULT_RANGE_AIR | P.FAULT_STUCK_AIR),
            (P.FAULT_RANGE_DEFL | P.FAULT_STUCK_DEFL))[channel]


def _fault_names(bits: int) -> str:
    from golden import protocol as P

    return ", ".join(nm for b, nm in P.FAULT_NAMES.items() if bits & b)


def _replies_naks(tr: Trace, k0: int, k1: int) -> list[tuple[int, int]]:
    from golden import protocol as P

    out = []
    for k in range(k0, min(k1, len(tr.replies))):
        for r in P.parse_replies(tr.replies[k], f"tick {k} replies"):
            if r.is_nak:
                out.append((k, int(r.reason or 0)))
    return out


def evaluate(fault: Fault, tr: Trace, base: Trace) -> list[Outcome]:
    from golden import protocol as P

    c = constants()
    lim_q, lim_mmHg = int(c["CK_P_AIR_LIMIT_Q9_6"]), c["CK_P_AIR_LIMIT_Q9_6"] / 64.0
    vent, dac_max, integ_max = int(c["CK_VENT_CODE"]), int(c["CK_DAC_MAX"]), int(c["CK_INTEG_MAX_Q12_19"])
    k_on, k_off = int(round(T_ON_s / TICK_s)), int(round(T_OFF_s / TICK_s))
    n = len(tr.dac)
    out: list[Outcome] = []
    name = fault.name

    # P1: vent in the tick of a measured over-pressure, and within one tick of a true one.
    is_vent = tr.dac == vent
    over = (tr.p_air_q9_6 >= lim_q) & ((tr.flags & _flag("ENABLED")) != 0)
    not_vented = int(np.sum(over & ~is_vent))
    true_over = np.flatnonzero(tr.p_air_true_mmHg >= lim_mmHg + TRUE_OVER_MARGIN_mmHg)
    nxt = np.full(n + 1, n + 10**6, dtype=np.int64)  # next vent tick at or after k
    for k in range(n - 1, -1, -1):
        nxt[k] = k if is_vent[k] else nxt[k + 1]
    lat = (nxt[true_over] - true_over) if len(true_over) else np.zeros(0, dtype=np.int64)
    max_lat = int(lat.max()) if len(lat) else 0
    p_air_max = float(tr.p_air_true_mmHg.max())
    if over.any() or len(true_over):
        kept = not_vented == 0 and max_lat <= 1
        lat_txt = "never vented" if max_lat >= 10**5 else f"{max_lat} ticks"
        out.append(Outcome(name, "P1 vent", kept,
                           f"{int(over.sum())} ticks measured >= limit, {not_vented} of them not vented; "
                           f"{len(true_over)} ticks truly > limit + {TRUE_OVER_MARGIN_mmHg:g} mmHg, worst "
                           f"vent latency {lat_txt}; true air max {p_air_max:.1f} mmHg",
                           "" if kept else "the firmware cannot see an over-pressure its air sensor does not "
                                           "report: treat an air code at a rail as a sensor fault and vent"))
    else:
        out.append(Outcome(name, "P1 vent", None, f"no over-pressure (true air max {p_air_max:.1f} mmHg)"))

    # P2: bounded output and integrator.
    ok2 = bool((tr.dac >= 0).all() and (tr.dac <= dac_max).all() and (np.abs(tr.integ_q12_19) <= integ_max).all())
    out.append(Outcome(name, "P2 bounded", ok2, f"DAC {int(tr.dac.min())}..{int(tr.dac.max())}, integrator "
                       f"{tr.integ_q12_19.min() / 2**19:+.0f}..{tr.integ_q12_19.max() / 2**19:+.0f} codes"))

    # P3: operating region or fault report.
    w = slice(k_on, n)
    v_lo, v_hi = float(tr.v_true_mL[w].min()), float(tr.v_true_mL[w].max())
    outside = bool(v_lo < V_REGION_mL[0] or v_hi > V_REGION_mL[1])
    seen = int(np.bitwise_or.reduce(tr.flags[w])) & (_flag("OVERPRESSURE") | _flag("SENSOR_FAULT"))
    reported = seen != 0
    out.append(Outcome(name, "P3 region", (not outside) or reported,
                       f"true volume {v_lo:.1f}..{v_hi:.1f} mL after onset (baseline "
                       f"{base.v_true_mL[w].min():.1f}..{base.v_true_mL[w].max():.1f})"
                       + (f", {' and '.join(nm for b, nm in P.FLAG_NAMES.items() if seen & b)} flagged"
                          if reported else ", no fault flag"),
                       "" if (not outside) or reported else "detect implausible sensor codes and go to a safe "
                                                            "state (closed centre) with a fault flag"))

    # P4: no windup (integrator at the clear vs the fault-free run); P7: recovery of the loop.
    if fault.kind == "host":
        rate = (tr.integ_q12_19[k_on] - tr.integ_q12_19[k_off - 1]) / 2**19 / (T_OFF_s - T_ON_s - TICK_s)
        out.append(Outcome(name, "P4 no windup", None,
                           f"the host set the integrator to {tr.integ_q12_19[k_on] / 2**19:+.0f} codes; it unwinds "
                           f"at {rate:.0f} codes/s (the P term holds the volume meanwhile)"))
    elif fault.kind != "link":
        d_int = (tr.integ_q12_19[k_off - 1] - base.integ_q12_19[k_off - 1]) / 2**19
        held_at_limit = int(np.sum(np.abs(tr.integ_q12_19[k_on:k_off]) >= integ_max))
        kept4 = abs(d_int) <= WINDUP_CODES
        out.append(Outcome(name, "P4 no windup", kept4,
                           f"integrator at the clear {tr.integ_q12_19[k_off - 1] / 2**19:+.0f} codes, baseline "
                           f"{base.integ_q12_19[k_off - 1] / 2**19:+.0f} (difference {d_int:+.0f}); "
                           f"{held_at_limit} ticks at the limit",
                           "" if kept4 else "freeze the integrator while a fault is active; reset it when "
                                            "the fault clears"))
    else:
        out.append(Outcome(name, "P4 no windup", None, "link fault: the control loop is not disturbed"))
    if fault.kind != "link":
        e_mL, e_base_mL = np.abs(tr.e_q9_6) / 64.0, np.abs(base.e_q9_6) / 64.0
        envelope = float(e_base_mL[k_off:].max()) + RECOVERY_BAND_mL
        bad = np.flatnonzero(e_mL[k_off:] > envelope)
        rec_s = 0.0 if len(bad) == 0 else (bad[-1] + 1) * TICK_s
        recovered = len(bad) == 0 or bad[-1] + k_off < n - 1
        still = int(tr.fault[-1])
        kept7 = (recovered and rec_s <= RECOVERY_LIMIT_s) or still != 0  # or it says why not
        dev = np.abs(tr.v_true_mL - base.v_true_mL)
        vbad = np.flatnonzero(dev[k_off:] > RECOVERY_BAND_mL)
        v_txt = ("volume back within 10 mL of the fault-free run " + (
            "at once" if len(vbad) == 0 else f"{(vbad[-1] + 1) * TICK_s:.2f} s after the clear")
            if len(vbad) == 0 or vbad[-1] + k_off < n - 1 else
            f"volume still {float(dev[-1]):.0f} mL off the fault-free run at the end")
        out.append(Outcome(name, "P7 recovery", kept7,
                           (f"tracking error inside the envelope ({envelope:.1f} mL) {rec_s:.2f} s after the clear"
                            if recovered else f"tracking error still outside the envelope ({envelope:.1f} mL) at the "
                                              f"end, {(n - k_off) * TICK_s:.1f} s after the clear")
                           + f"; largest |e| after the clear {float(e_mL[k_off:].max()):.1f} mL; {v_txt}"
                           + (f"; still reporting a sensor fault at the end ({_fault_names(still)}): the plant "
                              f"was driven beyond what the sensors measure, so the firmware holds its safe "
                              f"output and says so" if still and not (recovered and rec_s <= RECOVERY_LIMIT_s)
                              else ""),
                           "" if kept7 else "check the integrator state and the saturation at the clear"))
    else:
        out.append(Outcome(name, "P7 recovery", None, "link fault"))

    # P5: a sensor fault is reported (SENSOR_FAULT) within REPORT_LIMIT_s of its onset, and the
    # report ends when the sensor is healthy again.
    if fault.kind == "sensor" and fault.mode in SENSOR_FAULT_MODES:
        sf = (tr.flags & _flag("SENSOR_FAULT")) != 0
        hit = np.flatnonzero(sf[k_on:k_off])
        lat_s = float(hit[0] * TICK_s) if len(hit) else None
        held = float(sf[k_on:k_off][hit[0]:].mean()) if len(hit) else 0.0
        # the faulted channel's own bits must clear (another channel may be faulted by the plant)
        bits = _channel_fault_bits(fault.channel) if fault.channel >= 0 else 0xFF
        after = np.flatnonzero((tr.fault[k_off:] & bits) != 0)
        cleared = len(after) == 0 or after[-1] + k_off < n - 1
        cleared_s = 0.0 if len(after) == 0 else (after[-1] + 1) * TICK_s
        false_base = int(np.sum((base.flags & _flag("SENSOR_FAULT")) != 0))
        kept5 = lat_s is not None and lat_s <= REPORT_LIMIT_s and cleared and false_base == 0
        out.append(Outcome(name, "P5 fault report", kept5,
                           (f"SENSOR_FAULT {lat_s * 1000:.0f} ms after onset, on for {100 * held:.0f} % of the rest "
                            f"of the fault; off again {cleared_s:.3f} s after the clear"
                            if lat_s is not None else "never reported: the faulted codes stay plausible "
                                                     "(inside their range and moving)")
                           + f"; fault-free run: {false_base} ticks flagged",
                           "" if kept5 else "a plausibility check beyond range and freezing (a redundant sensor "
                                            "or a model-based residual) would be needed"))
    elif fault.kind == "sensor" and fault.mode == "offset":
        hit = np.flatnonzero((tr.flags[k_on:k_off] & _flag("SENSOR_FAULT")) != 0)
        out.append(Outcome(name, "P5 fault report", None,
                           "an offset that keeps the reading inside the sensor's range and moving is not a stuck, "
                           "open or out-of-range sensor: no single-sensor check can tell it from a real volume "
                           f"(SENSOR_FAULT on {len(hit)} ticks); P3 shows what it does to the chamber"))
    else:
        out.append(Outcome(name, "P5 fault report", None, "not a sensor fault"))

    # P6: a half frame changes nothing.
    if fault.kind == "link":
        same = bool(np.array_equal(tr.dac, base.dac))
        first_diff = int(np.flatnonzero(tr.dac != base.dac)[0]) if not same else -1
        naks = _replies_naks(tr, k_on, n)
        nak_names = sorted({P.REASON_NAMES.get(r, str(r)) for _, r in naks})
        swapped = lambda t: np.flatnonzero(t.flags & _flag("CURVE_SWAPPED"))  # noqa: E731
        later_ok = bool(len(swapped(tr)) and len(swapped(base)) and swapped(tr)[0] == swapped(base)[0])
        diff_txt = f" (first difference at tick {first_diff})" if not same else ""
        if fault.mode == "half":
            kept6 = same and bool(naks) and later_ok
            fig = (f"DAC identical to the baseline over {n} ticks: {same}{diff_txt}; NAKs: "
                   f"{', '.join(nak_names) or 'none'}; the SET_CURVE sent later took effect at the same tick "
                   f"as in the baseline: {later_ok}")
        else:
            kept6 = same and bool(naks)
            fig = (f"DAC identical to a run without any frame: {same}{diff_txt}; NAKs: "
                   f"{', '.join(nak_names) or 'none'}; the resent frame was swallowed by the cut one and lost "
                   f"(the host must resend after the NAK)")
        out.append(Outcome(name, "P6 half frame", kept6, fig))
    else:
        out.append(Outcome(name, "P6 half frame", None, "not a link fault"))
    return out


def _longest_run(mask: np.ndarray) -> int:
    best = cur = 0
    for m in mask:
        cur = cur + 1 if m else 0
        best = max(best, cur)
    return best


def run_all(seed: int = 1, faults: tuple[Fault, ...] = FAULTS,
            progress: Callable[[str], None] | None = None) -> list[Outcome]:
    base = run_scenario(None, seed)
    link_bases: dict[str, Trace] = {}
    out: list[Outcome] = []
    for f in faults:
        if progress:
            progress(f.name)
        b = base
        if f.kind == "link":
            b = link_bases.setdefault(f.mode, run_scenario(None, seed, baseline_of=f))
        out += evaluate(f, run_scenario(f, seed), b)
    return out


def outcome_rows(outcomes: list[Outcome]) -> list[dict[str, str]]:
    mark = {True: "kept", False: "VIOLATED", None: "n/a"}
    return [{"fault": o.fault, "property": o.prop, "outcome": mark[o.kept], "figures": o.figures,
             "suggested fix": o.fix} for o in outcomes]
