"""The panel's simulated bench: plant + bit-exact controller in real time, talking the framed host protocol.

One background thread steps ``ref.closed_loop.PlantSession`` (the nominal
plant, sensor noise, ADCs) and a controller from ``verify.panel.controllers``
(by default the bit-exact numba model of the firmware) at the controller's
500 Hz tick, paced to the wall clock (``speed`` = 1 is real time). Everything
between the panel and the controller is bytes: the panel's commands, already
validated by ``verify.panel.inputs``, pass ``check_request_frame`` once more
and are fed to the controller's byte input before the next tick (as the UART
RX ISR would); READ_STATE frames go out at the paper's 8 Hz; replies are split
into frames and parsed with ``golden.protocol``. The state lives here, not in
any browser, so clients may come and go.

Timing (CHOICE): a frame queued before tick k is delivered whole before tick k
(the link's byte time is neglected, as in the stimulus format); the READ_STATE
reply is built while the frame is received, so it reports the state after tick
k-1, and is time-stamped so.

Long runs (CHOICE): ``PlantSession`` keeps its logger rows and noise grid, so
every ``restart_every_s`` of simulated time, at the first tick of a beat, the
plant continues in a fresh session from the same state with the settings in
effect (pump phase shifted by < 1 tick at a beat start, where the pump flow is
zero; a new noise realisation). Memory stays bounded.

Never: builds a frame itself (``verify.panel.inputs``), or computes physics or
controller arithmetic (``ref``).
"""

from __future__ import annotations

import collections
import itertools
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from golden import protocol as proto
from ref.bench_params import BENCH, Bench
from ref.host_commands import EV_ORIFICE, EV_PUMP
from verify.panel import inputs
from verify.panel.controllers import make_controller

MAX_CATCHUP_TICKS = 250  # never run more than 0.5 s of ticks in one burst; fall behind instead
MESSAGE_KEEP = 200
FRAME_LOG_KEEP = 4000


@dataclass
class _Queued:
    cmd: inputs.Command
    origin: str  # "panel" or "readback"


def valve_opening_pct(u_mV: float, bench: Bench = BENCH) -> float:
    """Signed opening in %: + to supply (filling), - to exhaust (venting), 0 in the dead band (bench.md)."""
    v = bench.valve
    if u_mV > v.deadband_hi_mV:
        return 100.0 * (u_mV - v.deadband_hi_mV) / (v.u_max_mV - v.deadband_hi_mV)
    if u_mV < v.deadband_lo_mV:
        return -100.0 * (v.deadband_lo_mV - u_mV) / (v.deadband_lo_mV - v.u_min_mV)
    return 0.0


def regression(p: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """Least-squares ``v = a + b p``: (slope b, intercept a); NaN when p does not vary."""
    if p.size < 3 or float(np.ptp(p)) < 1e-9:
        return math.nan, math.nan
    b, a = np.polyfit(p, v, 1)
    return float(b), float(a)


class BenchSim:
    """The simulated bench. ``start()`` runs it in a thread; ``run_ticks(n)`` steps it synchronously."""

    def __init__(self, *, controller: str = "model", bench: Bench = BENCH, seed: int = 0, speed: float = 1.0,
                 noise: bool = True, readback_hz: float | None = None, restart_every_s: float = 300.0,
                 history: int = 4800, enable: bool = False) -> None:
        if not speed > 0:
            raise ValueError("speed must be > 0")
        self.bench = bench
        self.seed = seed
        self.speed = float(speed)
        self.noise = noise
        self.tick_s = bench.controller.ts_s
        self.tick_hz = bench.controller.tick_Hz
        self.readback_hz = float(readback_hz or bench.controller.readback_max_Hz)
        self.restart_every_s = restart_every_s
        self.ctl = make_controller(controller)
        self.controller_kind = self.ctl.name
        self._lock = threading.RLock()
        self._pending: collections.deque[_Queued] = collections.deque()
        self._plant_actions: collections.deque[tuple] = collections.deque()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.boot_id = f"{int(time.time() * 1000):x}"
        # plant
        self.pump = {"rate_bpm": bench.loop.pump_rate_bpm, "stroke_mL": bench.loop.stroke_volume_mL,
                     "systole_pct": 100.0 * bench.loop.systole_fraction}
        self.orifice_in2 = bench.loop.orifice_area_in2
        self._seeds = itertools.count(seed)
        self.session = self._new_session(None)
        self._sess_k0 = 0
        self.restarts = 0
        # counters and logs
        self.k = 0
        self._rb_index = 1  # the first READ_STATE after one read-back period (a state exists)
        self._prev_systole = False
        self._rx = bytearray()
        self._seq = 0
        self.readbacks: collections.deque[dict] = collections.deque(maxlen=history)
        self.graph_from_seq = 1  # the graph shows readbacks with seq >= this (reset button)
        self.graph_epoch = 0
        self.latest: dict | None = None
        self._curve_key: tuple | None = None
        self.curve_since_t_s = 0.0
        self._msg_seq = 0
        self.messages: collections.deque[dict] = collections.deque(maxlen=MESSAGE_KEEP)
        self._frame_seq = 0
        self.frames: collections.deque[dict] = collections.deque(maxlen=FRAME_LOG_KEEP)
        self.counts = collections.Counter()
        self.requested = {"slope": None, "intercept": None, "enabled": None}
        self._wall = {"t0": None, "k0": 0, "rtf": 0.0, "hist": collections.deque(maxlen=64)}
        self._fault: str | None = None
        if enable:
            self.submit(inputs.enable_command(True))

    # ---- construction ------------------------------------------------------------
    def _bench_now(self) -> Bench:
        return self.bench.with_loop(pump_rate_bpm=self.pump["rate_bpm"], stroke_volume_mL=self.pump["stroke_mL"],
                                    systole_fraction=self.pump["systole_pct"] / 100.0,
                                    orifice_area_in2=self.orifice_in2)

    def _new_session(self, x0: np.ndarray | None):
        from ref.closed_loop import PlantSession
        from ref.datapath_constants import DEFAULT_INTERCEPT_mL, DEFAULT_SLOPE_mL_per_mmHg

        return PlantSession(self._bench_now(), seed=next(self._seeds), x0=x0, noise=self.noise,
                            initial_curve=(DEFAULT_SLOPE_mL_per_mmHg, DEFAULT_INTERCEPT_mL), enabled=False)

    # ---- commands (any thread) ---------------------------------------------------
    def submit(self, cmd: inputs.Command, origin: str = "panel") -> None:
        """Queue a validated command for delivery before the next tick."""
        inputs.check_request_frame(cmd.frame)  # refuse here already, in the caller's thread
        with self._lock:
            if origin == "panel":
                f = cmd.fields
                if "slope_q4_12" in f:
                    self.requested["slope"] = f["slope_q4_12"] / 4096.0
                    self.requested["intercept"] = f["intercept_q9_6"] / 64.0
                if "on" in f:
                    self.requested["enabled"] = bool(f["on"])
                self._message("info", f"sent {cmd.label}")
        self._pending.append(_Queued(cmd, origin))

    def reject(self, err: Exception) -> None:
        with self._lock:
            self.counts["rejected"] += 1
            self._message("error", f"refused: {getattr(err, 'message', str(err))}")

    def set_pump(self, rate_bpm: float, stroke_mL: float, systole_pct: float) -> None:
        self._plant_actions.append(("pump", rate_bpm, stroke_mL, systole_pct))

    def set_orifice(self, area_in2: float) -> None:
        self._plant_actions.append(("orifice", area_in2))

    def reset_graph(self) -> None:
        with self._lock:
            self.graph_from_seq = self._seq + 1
            self.graph_epoch += 1

    # ---- the loop ----------------------------------------------------------------
    def _message(self, level: str, text: str) -> None:
        self._msg_seq += 1
        self.messages.append({"seq": self._msg_seq, "level": level, "text": text, "t_s": round(self.k * self.tick_s, 3),
                              "wall": time.strftime("%H:%M:%S")})

    def _apply_plant_actions(self) -> None:
        while self._plant_actions:
            act = self._plant_actions.popleft()
            with self._lock:
                if act[0] == "pump":
                    _, rate, stroke, systole = act
                    self.session.event(EV_PUMP, rate, systole / 100.0, stroke)
                    self.pump = {"rate_bpm": rate, "stroke_mL": stroke, "systole_pct": systole}
                    self._message("info", f"pump: {rate:g} bpm, {stroke:g} mL, systole {systole:g} % "
                                          f"(from the next beat)")
                else:
                    self.session.event(EV_ORIFICE, act[1])
                    self.orifice_in2 = act[1]
                    self._message("info", f"orifice: {act[1]:g} in^2")

    def _deliver(self) -> None:
        k_rb = int(math.floor(self._rb_index * self.tick_hz / self.readback_hz + 0.5))
        if self.k >= k_rb:
            self._pending.append(_Queued(inputs.read_state_command(), "readback"))
            self._rb_index += 1
        while self._pending:
            q = self._pending.popleft()
            fr = q.cmd.frame
            try:
                dec = inputs.check_request_frame(fr)  # the last gate: never a malformed frame
            except ValueError as exc:
                with self._lock:
                    self.counts["gate_refused"] += 1
                    self._message("error", f"not sent (kit bug): {exc}")
                continue
            self.ctl.rx(fr)
            with self._lock:
                self._frame_seq += 1
                self.counts["frames_" + proto.COMMAND_NAMES[dec["cmd"]]] += 1
                self.frames.append({"seq": self._frame_seq, "tick": self.k, "t_s": round(self.k * self.tick_s, 4),
                                    "cmd": proto.COMMAND_NAMES[dec["cmd"]], "hex": fr.hex(), "origin": q.origin,
                                    "fields": {k: v for k, v in dec.items() if k != "cmd"}})

    def _maybe_restart(self) -> None:
        from ref.plant_params import P_PUMP_PERIOD_s, P_PUMP_T0_s, P_PUMP_T_SWITCH_s

        s = self.session
        if s.t_s < self.restart_every_s or math.isfinite(s.prm[P_PUMP_T_SWITCH_s]):
            return
        period = s.prm[P_PUMP_PERIOD_s]
        phase = (s.t_s - s.prm[P_PUMP_T0_s]) % period
        if phase < self.tick_s - 1e-12:  # the first tick at or after a beat start
            self.session = self._new_session(s.x.copy())
            self.restarts += 1

    def _tick(self) -> None:
        from ref.pump import pump_flow_m3s

        self._apply_plant_actions()
        self._maybe_restart()
        self._deliver()
        s = self.session
        a0, a1, a2 = s.sense()
        dac = self.ctl.tick(a0, a1, a2)
        rep = self.ctl.pop_replies()
        if rep:
            self._rx.extend(rep)
            self._parse_replies()
        systole = pump_flow_m3s(s.t_s, s.prm) > 0.0
        s.advance(dac * inputs.mV_per_code())
        self._prev_systole = systole
        self.k += 1

    def _parse_replies(self) -> None:
        buf = self._rx
        while buf:
            if buf[0] != proto.SOF:
                with self._lock:
                    self.counts["reply_garbage"] += 1
                    self._message("error", f"reply byte 0x{buf[0]:02x} outside a frame dropped")
                del buf[0]
                continue
            if len(buf) < 2 or len(buf) < buf[1] + 4:
                return  # incomplete: wait for the rest
            n = buf[1] + 4
            chunk = bytes(buf[:n])
            del buf[:n]
            try:
                (reply,) = proto.parse_replies(chunk, source="controller reply")
            except Exception as exc:  # noqa: BLE001 -- a bad reply is shown, never fatal
                with self._lock:
                    self.counts["reply_bad"] += 1
                    self._message("error", f"bad reply {chunk.hex()}: {exc}")
                continue
            self._on_reply(reply)

    def _on_reply(self, reply: proto.Reply) -> None:
        with self._lock:
            if reply.is_nak:
                self.counts["naks"] += 1
                self._message("nak", reply.describe())
                return
            if reply.cmd == (proto.CMD_READ_STATE | proto.ACK_BIT):
                self._on_state(reply.state())
                return
            self.counts["acks"] += 1
            self._message("ack", reply.describe())

    def _on_state(self, st: dict[str, int]) -> None:
        t_s = (self.k - 1) * self.tick_s  # the state after the previous tick (see Timing)
        u_mV = st["dac"] * inputs.mV_per_code()
        self._seq += 1
        rb = {"seq": self._seq, "t_s": round(t_s, 4), "tick_fw": st["tick"], "dac": st["dac"], "u_mV": u_mV,
              "valve_pct": valve_opening_pct(u_mV, self.bench), "integ_mV": inputs.integ_q12_19_to_mV(st["integ_q12_19"]),
              "integ_q12_19": st["integ_q12_19"], "v_mL": st["v_q9_6"] / 64.0, "v_set_mL": st["v_set_q9_6"] / 64.0,
              "e_mL": st["e_q9_6"] / 64.0, "p_fluid_mmHg": st["p_fluid_q9_6"] / 64.0,
              "p_air_mmHg": st["p_air_q9_6"] / 64.0, "flags": st["flags"],
              "enabled": bool(st["flags"] & proto.FLAG_ENABLED),
              "overpressure": bool(st["flags"] & proto.FLAG_OVERPRESSURE),
              "saturated": bool(st["flags"] & (proto.FLAG_SAT_HIGH | proto.FLAG_SAT_LOW)),
              "sensor_fault": bool(st["flags"] & proto.FLAG_SENSOR_FAULT), "fault": st["fault"],
              "fault_names": " ".join(n for b, n in proto.FAULT_NAMES.items() if st["fault"] & b),
              "curve_kind": st["curve_kind"], "slope": st["slope_q4_12"] / 4096.0,
              "intercept": st["intercept_q9_6"] / 64.0, "tx_lost": st["tx_lost"], "version": st["version"],
              "systole": bool(self._prev_systole)}
        key = (st["curve_kind"], st["slope_q4_12"], st["intercept_q9_6"])
        if key != self._curve_key:
            if self._curve_key is not None:
                self._message("info", f"curve in effect: slope {rb['slope']:.4f} mL/mmHg, intercept "
                                      f"{rb['intercept']:.3f} mL")
            self._curve_key = key
            self.curve_since_t_s = t_s
        self.readbacks.append(rb)
        self.latest = rb

    def run_ticks(self, n: int) -> None:
        """Step ``n`` ticks now (synchronous; for tests and scripts; not while the thread runs)."""
        if self._thread is not None and self._thread.is_alive():
            raise RuntimeError("run_ticks while the real-time thread runs")
        for _ in range(n):
            self._tick()

    def _run(self) -> None:
        w = self._wall
        w["t0"], w["k0"] = time.monotonic(), self.k
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                target = w["k0"] + int((now - w["t0"]) * self.speed * self.tick_hz)
                n = target - self.k
                if n > MAX_CATCHUP_TICKS:  # cannot keep up: slip the wall reference, run slower than real time
                    w["k0"] += n - MAX_CATCHUP_TICKS
                    self.counts["slipped_ticks"] += n - MAX_CATCHUP_TICKS
                    n = MAX_CATCHUP_TICKS
                for _ in range(max(n, 0)):
                    self._tick()
                w["hist"].append((now, self.k))
                (t_a, k_a) = w["hist"][0]
                if now - t_a > 0.2:
                    w["rtf"] = (self.k - k_a) * self.tick_s / (now - t_a)
                self._stop.wait(0.004)
        except Exception as exc:  # noqa: BLE001 -- shown on the page; the server keeps serving
            with self._lock:
                self._fault = f"{type(exc).__name__}: {exc}"
                self._message("error", f"bench stopped: {self._fault}")
            raise

    def start(self) -> "BenchSim":
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="bench-sim", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    # ---- read side (any thread) --------------------------------------------------
    def fit(self) -> dict:
        """Regression of the read-back V on P since the curve in effect took over, after one transition beat.

        CHOICE: the first beat after a curve change is the transition beat (bench.md) and is left
        out; at most the last 6 beats are used. Systolic and diastolic parts separately, as the paper.
        """
        period = 60.0 / self.pump["rate_bpm"]
        t_from = self.curve_since_t_s + period
        rows = [r for r in self.readbacks if r["t_s"] >= t_from]
        if rows:
            t_last = rows[-1]["t_s"]
            rows = [r for r in rows if r["t_s"] >= t_last - 6 * period]
        out: dict = {"n": len(rows), "t_from_s": round(t_from, 3)}
        for name, sel in (("all", None), ("systolic", True), ("diastolic", False)):
            rr = [r for r in rows if sel is None or r["systole"] == sel]
            p = np.array([r["p_fluid_mmHg"] for r in rr])
            v = np.array([r["v_mL"] for r in rr])
            b, a = regression(p, v)
            out[name] = {"slope": None if math.isnan(b) else round(b, 4),
                         "intercept": None if math.isnan(a) else round(a, 2), "n": len(rr)}
        return out

    def snapshot(self, since: int = 0, msg_since: int = 0) -> dict:
        """What a client needs: new read-backs of the graph (all of them when ``since`` is 0), state, messages."""
        with self._lock:
            first = max(self.graph_from_seq, since + 1)
            rbs = [r for r in self.readbacks if r["seq"] >= first]
            graph = [[r["seq"], r["t_s"], round(r["p_fluid_mmHg"], 3), round(r["v_mL"], 3),
                      round(r["v_set_mL"], 3)] for r in rbs]
            sim = {"t_s": round(self.k * self.tick_s, 3), "tick": self.k, "rtf": round(self._wall["rtf"], 3),
                   "speed": self.speed, "controller": self.controller_kind, "restarts": self.restarts,
                   "fault": self._fault, "running": self._thread is not None and self._thread.is_alive(),
                   "readback_hz": self.readback_hz}
            mm = getattr(self.ctl, "mismatches", None)
            if mm is not None:
                sim["lockstep_mismatches"] = mm
            return {"boot_id": self.boot_id, "seq": self._seq, "graph_epoch": self.graph_epoch,
                    "graph_from_seq": self.graph_from_seq, "graph": graph, "latest": self.latest,
                    "messages": [m for m in self.messages if m["seq"] > msg_since], "msg_seq": self._msg_seq,
                    "requested": dict(self.requested), "pump": dict(self.pump), "orifice_in2": self.orifice_in2,
                    "counts": dict(self.counts), "sim": sim, "fit": self.fit()}

    def frame_log(self, since: int = 0) -> list[dict]:
        with self._lock:
            return [f for f in self.frames if f["seq"] > since]

    def readback_log(self) -> list[dict]:
        with self._lock:
            return list(self.readbacks)

