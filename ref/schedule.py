"""Run schedules: a strictly validated TOML/JSON description of a bench run, turned into loop events.

A schedule file (see ``ref/data/staircase.toml``)::

    duration_s = 48.0            # recorded time, s (0 < d <= 3600)
    seed = 1                     # sensor and logger noise seed (int >= 0)
    settle_s = 6.0               # pre-roll on the initial curve, not recorded (optional, 0..600)
    logger_phase_s = 0.00037     # DAQ start against the controller tick (optional, 0 <= x < 1/512)
    noise = true                 # sensor noise on/off (optional)
    [initial]                    # controller state at the start (optional)
    slope_mL_per_mmHg = 0.8
    intercept_mL = 100.0
    enabled = true
    [pump]                       # initial pump settings (optional; default bench.md)
    rate_bpm = 50.0
    systole_fraction = 0.3
    stroke_volume_mL = 80.0
    [orifice]                    # optional
    area_in2 = 0.0228
    [[events]]                   # any number, each with t_s and one action
    t_s = 12.0
    action = "set_curve"         # set_curve | set_nonlinear_curve | enable | disable |
    slope_mL_per_mmHg = 1.2      # set_integrator | pump | orifice
    intercept_mL = 100.0

Per action: ``set_curve`` (slope_mL_per_mmHg 0..5, intercept_mL 0..300),
``set_nonlinear_curve`` (p_mmHg: increasing list, v_mL: same length, each 50..300,
non-decreasing; the float controller interpolates it on a dense 0.1 mmHg table),
``enable`` / ``disable`` (no keys), ``set_integrator`` (value_mV within the
integrator limit), ``pump`` (any of rate_bpm 10..200, systole_fraction 0.05..0.95,
stroke_volume_mL 0..200; takes over at the next beat start), ``orifice``
(area_in2, 0 < a <= 0.5).

Any unknown key, wrong type or out-of-range value raises ``KitError`` naming the
file, the key path (``events[2].slope_mL_per_mmHg``) and the value.

Never: runs the simulation (``ref.experiments`` does) or writes files.
"""

from __future__ import annotations

import json
import math
import sys
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ref.bench_params import BENCH, Bench
from ref.datapath_constants import INTERCEPT_MAX_mL, INTERCEPT_MIN_mL, SLOPE_MAX_mL_per_mmHg
from ref.errors import KitError
from ref.host_commands import (CMD_ENABLE, CMD_SET_INTEGRATOR, CMD_SET_LINEAR, CMD_SET_TABLE, EV_ORIFICE,
                               EV_PUMP)
from ref.user_values import finite_float, short_value

TABLE_P_LO_mmHg = -40.0
TABLE_P_HI_mmHg = 300.0
TABLE_N = 3401  # 0.1 mmHg spacing

_RANGES = {
    "duration_s": (0.0, 3600.0, False, True),  # (lo, hi, lo_inclusive, hi_inclusive)
    "settle_s": (0.0, 600.0, True, True),
    "logger_phase_s": (0.0, 1.0 / 512.0, True, False),
    "slope_mL_per_mmHg": (0.0, SLOPE_MAX_mL_per_mmHg, True, True),
    "intercept_mL": (INTERCEPT_MIN_mL, INTERCEPT_MAX_mL, True, True),
    "rate_bpm": (10.0, 200.0, True, True),
    "systole_fraction": (0.05, 0.95, True, True),
    "stroke_volume_mL": (0.0, 200.0, True, True),
    "area_in2": (0.0, 0.5, False, True),
    "t_s": (0.0, 3600.0, True, True),
}


@dataclass
class Schedule:
    """A validated run: the bench (pump and orifice applied), initial state, timed events."""

    duration_s: float
    seed: int = 0
    settle_s: float = 0.0
    logger_phase_s: float = 0.37e-3
    noise: bool = True
    initial_slope: float = 0.8
    initial_intercept: float = 100.0
    initial_enabled: bool = True
    bench: Bench = BENCH
    events: list[tuple] = field(default_factory=list)  # (t_s, kind, a, b, c)
    tables: np.ndarray | None = None  # rows for CMD_SET_TABLE
    source: str = "<built-in>"

    def curve_kind_at(self, t_s: float) -> str:
        """``"linear"`` or ``"nonlinear"``: the kind of set-point curve the host has set at ``t_s``."""
        kind = "linear"
        for t, k, *_ in self.events:
            if t <= t_s + 1e-9 and k in (CMD_SET_LINEAR, CMD_SET_TABLE):
                kind = "linear" if k == CMD_SET_LINEAR else "nonlinear"
        return kind

    def sidecar(self) -> dict:
        lp = self.bench.loop
        return {"pump": {"rate_bpm": lp.pump_rate_bpm, "systole_fraction": lp.systole_fraction,
                         "stroke_volume_mL": lp.stroke_volume_mL},
                "orifice_area_in2": lp.orifice_area_in2,
                "supply_pressure_psi": self.bench.valve.supply_psi_gauge,
                "fluid": "40% glycerol in water, 22 C",
                "simulation": {"schedule": self.source, "seed": self.seed, "settle_s": self.settle_s,
                               "logger_phase_s": self.logger_phase_s, "duration_s": self.duration_s}}


class _V:
    """Validation helpers bound to one file."""

    def __init__(self, file: str) -> None:
        self.file = file

    def err(self, path: str, value: object, msg: str) -> KitError:
        return KitError(msg, file=self.file, field=path, value=short_value(value))

    def table(self, obj: object, path: str, allowed: set[str], required: set[str] = frozenset()) -> dict:
        if not isinstance(obj, dict):
            raise self.err(path, obj, "expected a table")
        for k in obj:
            if k not in allowed:
                raise self.err(f"{path}.{k}" if path else k, obj[k], f"unknown key (allowed: {', '.join(sorted(allowed))})")
        for k in required:
            if k not in obj:
                raise self.err(f"{path}.{k}" if path else k, None, "required key missing")
        return obj

    def number(self, obj: dict, key: str, path: str, rng_key: str | None = None) -> float:
        v = obj[key]
        p = f"{path}.{key}" if path else key
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(p, v, "expected a number")
        x = finite_float(v)
        lo, hi, lo_inc, hi_inc = _RANGES[rng_key or key]
        rng = f"{'[' if lo_inc else '('}{lo:g}, {hi:g}{']' if hi_inc else ')'}"
        if x is None:  # nan, inf, or an integer beyond a double (float() would overflow)
            raise self.err(p, v, "expected a finite number" if isinstance(v, float) else f"out of range {rng}")
        if (x < lo or (x == lo and not lo_inc)) or (x > hi or (x == hi and not hi_inc)):
            raise self.err(p, v, f"out of range {rng}")
        return x

    def boolean(self, obj: dict, key: str, path: str) -> bool:
        v = obj[key]
        if not isinstance(v, bool):
            raise self.err(f"{path}.{key}" if path else key, v, "expected true or false")
        return v

    def integer(self, obj: dict, key: str, path: str, lo: int = 0, hi: int = 2**63 - 1) -> int:
        v = obj[key]
        p = f"{path}.{key}" if path else key
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(p, v, "expected an integer")
        if not lo <= v <= hi:
            raise self.err(p, v, f"out of range [{lo}, {hi}]")
        return v

    def num_list(self, obj: dict, key: str, path: str) -> np.ndarray:
        v = obj[key]
        p = f"{path}.{key}"
        if not isinstance(v, list) or len(v) < 2:
            raise self.err(p, v, "expected a list of at least 2 numbers")
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or finite_float(x) is None:
                raise self.err(f"{p}[{i}]", x, "expected a finite number (in range of a double)")
        return np.asarray(v, dtype=float)


_EVENT_KEYS = {
    "set_curve": ({"slope_mL_per_mmHg", "intercept_mL"}, {"slope_mL_per_mmHg", "intercept_mL"}),
    "set_nonlinear_curve": ({"p_mmHg", "v_mL"}, {"p_mmHg", "v_mL"}),
    "enable": (set(), set()),
    "disable": (set(), set()),
    "set_integrator": ({"value_mV"}, {"value_mV"}),
    "pump": ({"rate_bpm", "systole_fraction", "stroke_volume_mL"}, set()),
    "orifice": ({"area_in2"}, {"area_in2"}),
}


def load_schedule_text(text: str, file: str, fmt: str, bench: Bench = BENCH) -> Schedule:
    try:
        data = tomllib.loads(text) if fmt == "toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise KitError(f"not valid {fmt.upper()}: {exc}", file=file) from exc
    except ValueError:  # both parsers: Python's int-conversion limit
        raise KitError(f"not valid {fmt.upper()}: number out of range (an integer of more than "
                       f"{sys.get_int_max_str_digits()} digits)", file=file) from None
    except RecursionError:
        raise KitError(f"not valid {fmt.upper()}: nested too deeply", file=file) from None
    return parse_schedule(data, file, bench)


def load_schedule(path: str | Path, bench: Bench = BENCH) -> Schedule:
    """Read and validate a schedule file (``.toml`` or ``.json``)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".toml", ".json"):
        raise KitError("schedule file must end in .toml or .json", file=p, value=p.suffix)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise KitError(f"cannot read the schedule: {exc.strerror}", file=p) from exc
    except UnicodeDecodeError as exc:
        raise KitError(f"not UTF-8 text (byte {exc.start})", file=p) from exc
    return load_schedule_text(text, str(p), suffix[1:], bench)


def parse_schedule(data: object, file: str = "<schedule>", bench: Bench = BENCH) -> Schedule:
    v = _V(file)
    top = v.table(data, "", {"duration_s", "seed", "settle_s", "logger_phase_s", "noise", "initial", "pump",
                             "orifice", "events"}, {"duration_s"})
    sch = Schedule(duration_s=v.number(top, "duration_s", ""), source=file)
    if "seed" in top:
        sch.seed = v.integer(top, "seed", "", 0, 2**32 - 1)
    if "settle_s" in top:
        sch.settle_s = v.number(top, "settle_s", "")
    if "logger_phase_s" in top:
        sch.logger_phase_s = v.number(top, "logger_phase_s", "")
    if "noise" in top:
        sch.noise = v.boolean(top, "noise", "")
    if "initial" in top:
        ini = v.table(top["initial"], "initial", {"slope_mL_per_mmHg", "intercept_mL", "enabled"})
        if "slope_mL_per_mmHg" in ini:
            sch.initial_slope = v.number(ini, "slope_mL_per_mmHg", "initial")
        if "intercept_mL" in ini:
            sch.initial_intercept = v.number(ini, "intercept_mL", "initial")
        if "enabled" in ini:
            sch.initial_enabled = v.boolean(ini, "enabled", "initial")
    loop_kw: dict[str, float] = {}
    if "pump" in top:
        pm = v.table(top["pump"], "pump", {"rate_bpm", "systole_fraction", "stroke_volume_mL"})
        for key, field_name in (("rate_bpm", "pump_rate_bpm"), ("systole_fraction", "systole_fraction"),
                                ("stroke_volume_mL", "stroke_volume_mL")):
            if key in pm:
                loop_kw[field_name] = v.number(pm, key, "pump")
    if "orifice" in top:
        orf = v.table(top["orifice"], "orifice", {"area_in2"}, {"area_in2"})
        loop_kw["orifice_area_in2"] = v.number(orf, "area_in2", "orifice")
    sch.bench = bench.with_loop(**loop_kw) if loop_kw else bench
    pump_now = [sch.bench.loop.pump_rate_bpm, sch.bench.loop.systole_fraction, sch.bench.loop.stroke_volume_mL]
    evs = top.get("events", [])
    if not isinstance(evs, list):
        raise v.err("events", evs, "expected an array of tables ([[events]])")
    tables: list[np.ndarray] = []
    integ_lim = bench.controller.integrator_limit_codes * bench.converters.dac_mV_per_code
    parsed = []
    for i, ev in enumerate(evs):
        path = f"events[{i}]"
        if not isinstance(ev, dict):
            raise v.err(path, ev, "expected a table")
        action = ev.get("action")
        if action not in _EVENT_KEYS:
            raise v.err(f"{path}.action", action, f"unknown or missing action (one of {', '.join(_EVENT_KEYS)})")
        allowed, required = _EVENT_KEYS[action]
        v.table(ev, path, allowed | {"t_s", "action"}, required | {"t_s"})
        t = v.number(ev, "t_s", path)
        if t > sch.duration_s:
            raise v.err(f"{path}.t_s", ev["t_s"], f"after the end of the run ({sch.duration_s:g} s)")
        parsed.append((t, i, action, ev, path))
    parsed.sort(key=lambda r: (r[0], r[1]))  # pump settings resolve in time order
    for t, i, action, ev, path in parsed:
        if action == "set_curve":
            sch.events.append((t, CMD_SET_LINEAR, v.number(ev, "slope_mL_per_mmHg", path),
                               v.number(ev, "intercept_mL", path), 0.0))
        elif action == "set_nonlinear_curve":
            p = v.num_list(ev, "p_mmHg", path)
            vv = v.num_list(ev, "v_mL", path)
            if len(p) != len(vv):
                raise v.err(f"{path}.v_mL", ev["v_mL"], f"must have as many entries as p_mmHg ({len(p)})")
            if np.any(np.diff(p) <= 0):
                k = int(np.flatnonzero(np.diff(p) <= 0)[0]) + 1
                raise v.err(f"{path}.p_mmHg[{k}]", float(p[k]), "pressures must be strictly increasing")
            ctl = bench.controller
            bad = np.flatnonzero((vv < ctl.v_set_min_mL) | (vv > ctl.v_set_max_mL))
            if bad.size:
                raise v.err(f"{path}.v_mL[{bad[0]}]", float(vv[bad[0]]),
                            f"out of range [{ctl.v_set_min_mL:g}, {ctl.v_set_max_mL:g}]")
            if np.any(np.diff(vv) < 0):
                k = int(np.flatnonzero(np.diff(vv) < 0)[0]) + 1
                raise v.err(f"{path}.v_mL[{k}]", float(vv[k]), "volumes must be non-decreasing")
            grid = np.linspace(TABLE_P_LO_mmHg, TABLE_P_HI_mmHg, TABLE_N)
            tables.append(np.interp(grid, p, vv))
            sch.events.append((t, CMD_SET_TABLE, float(len(tables) - 1), TABLE_P_LO_mmHg, TABLE_P_HI_mmHg))
        elif action in ("enable", "disable"):
            sch.events.append((t, CMD_ENABLE, 1.0 if action == "enable" else 0.0, 0.0, 0.0))
        elif action == "set_integrator":
            val = ev["value_mV"]
            if isinstance(val, bool) or not isinstance(val, (int, float)) \
                    or (isinstance(val, float) and not math.isfinite(val)):
                raise v.err(f"{path}.value_mV", val, f"expected a number within +-{integ_lim:.2f} mV")
            x = finite_float(val)  # None: an integer beyond a double
            if x is None or abs(x) > integ_lim:
                raise v.err(f"{path}.value_mV", val, f"out of range +-{integ_lim:.2f} mV (the integrator limit)")
            sch.events.append((t, CMD_SET_INTEGRATOR, x, 0.0, 0.0))
        elif action == "pump":
            for j, key in enumerate(("rate_bpm", "systole_fraction", "stroke_volume_mL")):
                if key in ev:
                    pump_now[j] = v.number(ev, key, path)
            sch.events.append((t, EV_PUMP, pump_now[0], pump_now[1], pump_now[2]))
        elif action == "orifice":
            sch.events.append((t, EV_ORIFICE, v.number(ev, "area_in2", path), 0.0, 0.0))
    if tables:
        sch.tables = np.vstack(tables)
    return sch


def replace_schedule(s: Schedule, **kw) -> Schedule:
    return replace(s, **kw)
