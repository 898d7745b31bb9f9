"""The golden stimulus sets: seeded, deterministic generators, one function per set.

Three families (issue 3): ``closed_*`` -- the host-built firmware driving the
nominal plant (``ref.plant``) through ctypes, recorded as ADC codes and host
frames so the run replays open-loop; ``edge_*`` -- rails, steps, saturation,
over-pressure, every command and every kind of malformed frame, table loads
good and bad; ``random_*`` -- seeded random streams. ``SETS`` maps a set's
name to its generator; ``golden.manifest.capture`` writes them.

Never: writes vectors (they come from the C harness), or uses an unseeded
random source.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Callable

import numpy as np

from golden import protocol as P
from golden.stimulus import Stimulus, StimulusBuilder
from ref.bench_params import BENCH, STAIRCASE_INTERCEPT_mL, STAIRCASE_SLOPES_mL_per_mmHg
from ref.datapath_constants import build_constants

ADC_MAX = 1023


def adc_code(x: float, channel: str) -> int:
    """The code a noiseless sensor reading ``x`` (channel units) gives: bench.md's converter."""
    conv = BENCH.converters
    ch = getattr(conv, channel)
    v = min(max(ch.to_volts(x), conv.rail_lo_V), conv.rail_hi_V)
    return int(min(ADC_MAX, np.floor(v / conv.adc_vref_V * conv.adc_codes)))


def overpressure_code() -> int:
    """The smallest air-pressure code the firmware treats as over-pressure (integer search)."""
    c = build_constants().as_dict()
    for code in range(ADC_MAX + 1):
        if (code * c["CK_P_GAIN"] + c["CK_P_OFFSET"]) >> 16 >= c["CK_P_AIR_LIMIT_Q9_6"]:
            return code
    raise AssertionError("the over-pressure limit is above the ADC range")


def _operating(n: int, phase: int = 0) -> np.ndarray:
    """A plausible operating point (100 mmHg, near-zero deflection) with a slow integer
    triangle wave on every channel, so the PI output moves."""
    t = np.arange(phase, phase + n)
    tri = lambda period, amp: (amp * np.abs(((t % period) / period) * 4 - 2) - amp).astype(np.int64)  # noqa: E731
    base = np.array([adc_code(100.0, "fluid"), adc_code(95.0, "air"), adc_code(0.0, "deflection")])
    adc = base[None, :] + np.stack([tri(600, 60), tri(600, 55), tri(777, 40)], axis=1)
    return np.clip(adc, 0, ADC_MAX)


class _Script:
    """A StimulusBuilder with a running operating-point background."""

    def __init__(self, name: str, description: str) -> None:
        self.b = StimulusBuilder({"set": name, "description": description, "generator": "golden.stimuli"})
        self.phase = 0

    def run(self, n: int, adc: np.ndarray | tuple[int, int, int] | None = None) -> None:
        if adc is None:
            arr = _operating(n, self.phase)
        else:
            arr = np.broadcast_to(np.asarray(adc, dtype=np.int64).reshape(-1, 3), (n, 3))
        self.phase += n
        self.b.ticks(arr)

    def send(self, *frames: bytes, wait: int = 3) -> None:
        for f in frames:
            self.b.send(f)
        self.run(max(wait, 1))

    def build(self) -> Stimulus:
        return self.b.build()


def _curve_tables() -> dict[str, list[int]]:
    """The nonlinear curves the stimuli load, with their parameters fixed here (not the
    library's defaults, so a change of defaults does not change the committed stimuli):
    Langewouters' arctangent with P0 = 90 mmHg, P1 = 50 mmHg, and an exponential with
    p_ref = 150 mmHg, both through (50 mmHg, 50 mL) and (250 mmHg, 300 mL)."""
    from ref.setpoint_curves import ArctanCurve, ExponentialCurve

    return {"arctan": [int(v) for v in ArctanCurve.through(90.0, 50.0).table_q9_6()],
            "exponential": [int(v) for v in ExponentialCurve.through(150.0).table_q9_6()]}


# ---- edge cases ------------------------------------------------------------------------

def edge_adc() -> Stimulus:
    """Every rail on every channel, steps between rails, sustained saturation both ways,
    over-pressure around the limit, full code sweeps."""
    s = _Script("edge_adc", __doc__ or "")
    s.run(20)
    s.send(P.encode_set_enable(1), wait=200)
    rails = (0, ADC_MAX)
    for enabled in (1, 0):
        s.send(P.encode_set_enable(enabled), wait=1)
        for a0 in rails:
            for a1 in rails:
                for a2 in rails:
                    s.run(39, (a0, a1, a2))
                    s.b.send(P.encode_read_state())  # the fault byte, read back in the rails
                    s.run(1, (a0, a1, a2))
                    s.run(10)
    s.send(P.encode_set_enable(1), wait=100)
    # Steps between rails on one channel at a time, every tick then every 10 ticks.
    for ch in range(3):
        for period in (1, 10, 97):
            base = _operating(400, s.phase)
            base[:, ch] = np.where((np.arange(400) // period) % 2 == 0, 0, ADC_MAX)
            s.b.ticks(base)
            s.phase += 400
        s.run(100)
    # Frozen sensors: one channel at a time holds its code for 300 ticks (stuck from tick 250;
    # the deflection only because the set point keeps moving), then moves again.
    for ch in range(3):
        op = _operating(300, s.phase)
        op[:, ch] = op[0, ch]
        s.b.ticks(op[:290])
        s.b.send(P.encode_read_state())
        s.b.ticks(op[290:])
        s.phase += 300
        s.run(100)
    # Sustained saturation inside every sensor's plausible range (a rail is a sensor fault):
    # e = +250 mL (output low rail), then e = -250 mL (high rail), then recovery. The
    # pressure codes alternate by one LSB, as a live sensor's noise makes them.
    c = build_constants().as_dict()
    ok_air = adc_code(95.0, "air")
    lsb = np.arange(3000) % 2
    hi_p, lo_p = c["CK_P_CODE_MAX"] - 1, c["CK_P_CODE_MIN"]
    lo_w, hi_w = c["CK_DEFL_CODE_MIN"] + 1, c["CK_DEFL_CODE_MAX"] - 1
    s.b.ticks(np.stack([hi_p + lsb, ok_air + lsb, np.full(3000, lo_w)], axis=1))
    s.phase += 3000
    s.run(1000)
    s.b.ticks(np.stack([lo_p + lsb, ok_air + lsb, np.full(3000, hi_w)], axis=1))
    s.phase += 3000
    s.run(1000)
    # Over-pressure: around the limit code, enabled and disabled; held, then released.
    lim = overpressure_code()
    for enabled in (1, 0, 1):
        s.send(P.encode_set_enable(enabled), wait=1)
        for code in range(lim - 3, lim + 4):
            op = _operating(20, s.phase)
            op[:, 1] = code
            s.b.ticks(op)
            s.phase += 20
    op = _operating(600, s.phase)
    op[:, 1] = ADC_MAX
    s.b.ticks(op)
    s.phase += 600
    s.run(300)
    # Full sweeps 0..1023 of each channel, for the default curve, a steep one and a flat one.
    for curve in ((None, None), (P.CMD_SET_CURVE, (20480, 0)), (P.CMD_SET_CURVE, (0, 19200)),
                  (P.CMD_SET_CURVE, (20480, 19200))):
        if curve[0] is not None:
            s.send(P.encode_set_curve(*curve[1], q=True), wait=20)  # the fill takes 13 ticks
        for ch in range(3):
            op = _operating(1024, s.phase)
            op[:, ch] = np.arange(1024)
            if ch == 1:
                op[:, 1] = np.minimum(op[:, 1], lim - 1)  # keep the air below the limit: PI active
            s.b.ticks(op)
            s.phase += 1024
            s.run(50)
    # The air sweep up to the top, and the fluid channel sweeping down.
    op = _operating(1024, s.phase)
    op[:, 1] = np.arange(1024)
    s.b.ticks(op)
    op = _operating(1024, s.phase)
    op[:, 0] = np.arange(1023, -1, -1)
    s.b.ticks(op)
    s.phase += 2048
    s.run(200)
    return s.build()


def _raw_frame(ln: int, cmd: int, payload: bytes, crc_xor: int = 0) -> bytes:
    body = bytes([ln & 0xFF, cmd]) + payload
    return bytes([P.SOF]) + body + bytes([P.crc8(body) ^ crc_xor])


def edge_protocol() -> Stimulus:
    """Every command valid and at its range boundaries; every kind of malformed frame
    (bad CRC, bad length, unknown command, out of range, truncated + timeout, garbage,
    queue overflow); each followed by READ_STATE so 'changes nothing' is on record."""
    c = build_constants().as_dict()
    imax = c["CK_INTEG_MAX_Q12_19"]
    s = _Script("edge_protocol", __doc__ or "")
    rs = P.encode_read_state()
    s.run(10)
    valid = [P.encode_set_enable(1), P.encode_set_curve(1.2, 100.0), P.encode_set_curve(0, 0, q=True),
             P.encode_set_curve(c["CK_SLOPE_MAX_Q4_12"], c["CK_INTERCEPT_MAX_Q9_6"], q=True),
             P.encode_set_curve(c["CK_SLOPE_MAX_Q4_12"], c["CK_INTERCEPT_MIN_Q9_6"], q=True),
             P.encode_set_curve(0.8, 100.0),
             P.encode_set_integrator(imax), P.encode_set_integrator(-imax), P.encode_set_integrator(0),
             P.encode_set_integrator(12345), P.encode_read_table_entry(0), P.encode_read_table_entry(64),
             P.encode_read_table_entry(31), P.encode_table_abort(), P.encode_set_enable(0), P.encode_set_enable(1),
             P.encode_table_begin(), P.encode_table_abort(), rs]
    for f in valid:
        s.send(f, rs, wait=4)
    # Bad CRC on every command kind (each bit of the CRC flipped once over the set).
    for k, f in enumerate(valid[:9]):
        bad = bytearray(f)
        bad[-1] ^= 1 << (k % 8)
        s.send(bytes(bad), rs, wait=3)
    # A payload byte corrupted (CRC no longer matches).
    f = bytearray(P.encode_set_curve(1.6, 100.0))
    f[4] ^= 0x10
    s.send(bytes(f), rs, wait=3)
    # Bad length: LEN above the maximum, and LEN not the command's.
    for ln in (P.MAX_PAYLOAD + 1, 0x20, 0xFF):
        s.send(bytes([P.SOF, ln, P.CMD_SET_CURVE]) + bytes(8), rs, wait=8)
    for cmd, want in P.REQUEST_LEN.items():
        for ln in {want - 1, want + 1, 0 if want else 2} - {-1, want}:
            if ln <= P.MAX_PAYLOAD:
                s.send(_raw_frame(ln, cmd, bytes(range(1, ln + 1))), rs, wait=3)
    # Unknown commands.
    for cmd in (0x00, 0x05, 0x0F, 0x15, 0x7F, 0x80, 0x81, 0xFE, 0xFF):
        s.send(_raw_frame(0, cmd, b""), _raw_frame(2, cmd, b"\x01\x02"), rs, wait=3)
    # Out of range.
    for f in (P.encode_set_curve(c["CK_SLOPE_MAX_Q4_12"] + 1, 6400, q=True, check=False),
              P.encode_set_curve(0xFFFF, 6400, q=True, check=False),
              P.encode_set_curve(3277, c["CK_INTERCEPT_MIN_Q9_6"] - 1, q=True, check=False),
              P.encode_set_curve(3277, c["CK_INTERCEPT_MAX_Q9_6"] + 1, q=True, check=False),
              P.encode_set_curve(3277, -32768, q=True, check=False),
              P.encode_set_enable(2), P.encode_set_enable(255),
              P.encode_set_integrator(imax + 1), P.encode_set_integrator(-imax - 1),
              P.encode_set_integrator(2**31 - 1), P.encode_set_integrator(-2**31),
              P.encode_read_table_entry(65), P.encode_read_table_entry(255)):
        s.send(f, rs, wait=3)
    # Sequence errors outside a table load.
    s.send(P.encode_table_entry(0, 6400), P.encode_table_commit(), rs, wait=3)
    # Truncated frames: each prefix of a SET_CURVE, left to time out (CK_RX_TIMEOUT_TICKS).
    full = P.encode_set_curve(2.0, 100.0)
    for cut in range(1, len(full)):
        s.send(full[:cut], wait=c["CK_RX_TIMEOUT_TICKS"] + 3)
        s.send(rs, wait=2)
    # Split across ticks: one byte per tick (completes in time), then gaps at the limit.
    f = P.encode_set_integrator(-4242)
    for gap in (1, c["CK_RX_TIMEOUT_TICKS"] - 1, c["CK_RX_TIMEOUT_TICKS"]):
        s.b.send(f[:1])
        s.run(gap)
        s.b.send(f[1:])
        s.run(3)
        s.send(rs, wait=2)
    for k in range(len(f)):
        s.b.send(f[k:k + 1])
        s.run(1)
    s.send(rs, wait=2)
    # Garbage between frames (no start byte), then with stray start bytes.
    s.send(bytes([0x00, 0xFF, 0x13, 0x37, 0x5A, 0xA4]) + P.encode_set_enable(1) + b"\x01\x02\x03", rs, wait=3)
    s.send(bytes([0xA5, 0x00, 0x00, 0x00]) + P.encode_set_enable(1), rs, wait=3)  # a stray SOF eats the next frame
    s.send(bytes([0xA5, 0x03]), wait=1)
    s.send(P.encode_read_state(), wait=c["CK_RX_TIMEOUT_TICKS"] + 2)
    s.send(rs, wait=3)
    # Reply-queue overflow: more READ_STATEs in one tick than the queue holds, then NAKs, then lost replies.
    s.send(rs * 8, wait=3)
    s.send(P.encode_set_enable(1) * 40, wait=3)
    s.send(rs * 3 + P.encode_set_curve(9.0, 0, check=False) * 30, wait=3)
    s.send(rs * 3 + P.encode_set_enable(1) * 4 + rs * 4, wait=3)  # 19 bytes left: NAK overflow x3, then lost
    s.send(rs, wait=3)
    # More than 255 host bytes queued before one tick are spread over the following ticks.
    s.send(P.encode_read_table_entry(7) * 60, wait=10)
    s.run(200)
    return s.build()


def edge_tables() -> Stimulus:
    """Set-point table loads: good (arctan, exponential, flat), interrupted (new BEGIN,
    ABORT, timeout inside an entry frame), non-monotone, out of range, out of order,
    incomplete commit, commands that collide with a load or a pending curve."""
    c = build_constants().as_dict()
    lo, hi, n = c["CK_V_SET_MIN_Q9_6"], c["CK_V_SET_MAX_Q9_6"], c["CK_SP_TABLE_LEN"]
    tabs = _curve_tables()
    s = _Script("edge_tables", __doc__ or "")
    rs = P.encode_read_state()
    s.send(P.encode_set_enable(1), wait=300)

    def load(entries: list[int], commit: bool = True, per_tick: int = 9, wait: int = 5) -> None:
        frames = P.encode_table_load(entries, commit=commit, check=False)
        for k in range(0, len(frames), per_tick):
            s.send(*frames[k:k + per_tick], wait=1)
        s.send(rs, wait=wait)

    def read_all() -> None:
        for j in range(0, n, 16):
            s.send(*(P.encode_read_table_entry(i) for i in range(j, min(n, j + 16))), wait=1)

    s.send(P.encode_set_integrator(300 << 19), wait=50)
    load(tabs["arctan"], wait=600)
    read_all()
    s.send(P.encode_set_integrator(-(200 << 19)), wait=20)
    load(tabs["exponential"], per_tick=66, wait=600)  # the whole load in one tick's bytes
    read_all()
    load([lo] * n, wait=200)  # flat: equal entries are non-decreasing
    load([hi] * n, wait=200)
    load(tabs["arctan"], wait=300)
    # Interrupted: BEGIN, 30 entries, silence; BEGIN again restarts the load.
    load(tabs["exponential"][:30], commit=False, wait=200)
    load(tabs["exponential"], wait=300)
    # Interrupted by ABORT; a COMMIT after it is a sequence error; entries after it too.
    load(tabs["arctan"][:40], commit=False, wait=20)
    s.send(P.encode_table_abort(), P.encode_table_commit(), P.encode_table_entry(40, tabs["arctan"][40]), rs, wait=50)
    # Timeout inside an entry frame: the load survives, the entry is resent.
    frames = P.encode_table_load(tabs["arctan"], commit=True)
    s.send(*frames[:11], wait=1)
    s.send(frames[11][:3], wait=c["CK_RX_TIMEOUT_TICKS"] + 2)
    for k in range(11, len(frames), 10):
        s.send(*frames[k:k + 10], wait=1)
    s.send(rs, wait=300)
    # Non-monotone (one dip, then a dip at the last entry): commit refused, old curve kept.
    for dip_at in (20, n - 1):
        bad = list(tabs["exponential"])
        bad[dip_at] = bad[dip_at - 1] - 1
        load(bad, wait=50)
        s.send(P.encode_table_abort(), rs, wait=50)
    # Out of range entries (below 50 mL, above 300 mL, index 65): refused, the load continues.
    frames = P.encode_table_load(tabs["exponential"], commit=True)
    s.send(*frames[:6], wait=1)
    s.send(P.encode_table_entry(5, lo - 1), P.encode_table_entry(5, hi + 1), P.encode_table_entry(n, lo),
           P.encode_table_entry(200, lo), rs, wait=2)
    # Out of order: skip, repeat, go back.
    s.send(P.encode_table_entry(7, tabs["exponential"][7]), P.encode_table_entry(4, tabs["exponential"][4]),
           rs, wait=2)
    for k in range(6, len(frames) - 1, 10):
        s.send(*frames[k:min(k + 10, len(frames) - 1)], wait=1)
    # Incomplete commit (64 of 65), then the last entry and a good commit.
    load(tabs["exponential"][:n - 1], commit=False, wait=2)
    s.send(P.encode_table_commit(), rs, wait=5)
    s.send(P.encode_table_entry(n - 1, tabs["exponential"][n - 1]), P.encode_table_commit(), rs, wait=300)
    # Commit with zero entries.
    s.send(P.encode_table_begin(), P.encode_table_commit(), P.encode_table_abort(), rs, wait=5)
    # SET_CURVE during a load: sequence error; after ABORT: accepted.
    s.send(P.encode_table_begin(), P.encode_set_curve(1.6, 100.0), rs, wait=3)
    s.send(P.encode_table_abort(), P.encode_set_curve(1.6, 100.0), rs, wait=300)
    # A commit and a BEGIN before the same tick: BEGIN refused (a curve is pending).
    load(tabs["arctan"][:n], commit=False, wait=1)
    s.send(P.encode_table_commit(), P.encode_table_begin(), rs, wait=200)
    # A commit then SET_CURVE before the same tick: the last one wins.
    load(tabs["exponential"], commit=False, wait=1)
    s.send(P.encode_table_commit(), P.encode_set_curve(2.0, 100.0), rs, wait=200)
    # A linear curve fills over CK_SP_FILL_PER_TICK-entry ticks: a second one mid-fill restarts it
    # (last wins); TABLE_BEGIN mid-fill is a sequence error.
    s.send(P.encode_set_curve(1.2, 100.0), wait=6)
    s.send(P.encode_set_curve(2.0, 100.0), rs, wait=4)
    s.send(P.encode_table_begin(), rs, wait=300)
    # SET_INTEGRATOR before the tick a new curve swaps in: the swap zeroes it.
    s.send(P.encode_set_curve(0.8, 100.0), P.encode_set_integrator(500 << 19), rs, wait=50)
    # Disabled while a table swaps in: integrator still reset, output stays at the centre.
    s.send(P.encode_set_enable(0), wait=20)
    load(tabs["arctan"], wait=100)
    s.send(P.encode_set_enable(1), wait=400)
    read_all()
    return s.build()


# ---- closed loop: the host-built firmware driving the nominal plant ---------------------

READBACK_EVERY_TICKS = 63  # READ_STATE at ~8 Hz (bench.md: read-backs reach the host at up to 8 Hz)
LINK_BYTES_PER_TICK = 23  # 115200 baud, 10 bits a byte: 23 bytes per 2 ms tick


def _closed_loop(name: str, description: str, duration_s: float, schedule: list[tuple[float, object]],
                 seed: int) -> Stimulus:
    """Run the firmware (ctypes) against ``ref.closed_loop.PlantSession`` and record what it saw.

    ``schedule``: (t_s, action) with action a list of request frames (sent through a
    link of LINK_BYTES_PER_TICK bytes per tick) or a ("pump"/"orifice", a, b, c) plant event.
    """
    from golden.build import Firmware
    from ref.closed_loop import PlantSession
    from ref.host_commands import EV_ORIFICE, EV_PUMP

    fw = Firmware()
    plant = PlantSession(BENCH, seed=seed, initial_curve=(STAIRCASE_SLOPES_mL_per_mmHg[0], STAIRCASE_INTERCEPT_mL))
    b = StimulusBuilder({"set": name, "description": description, "seed": seed, "duration_s": duration_s,
                         "generator": "golden.stimuli (firmware in the loop, ref.closed_loop.PlantSession)"})
    n_ticks = int(round(duration_s * BENCH.controller.tick_Hz))
    pending = sorted(schedule, key=lambda e: e[0])
    link = bytearray(P.encode_set_enable(1))
    mV_per_code = BENCH.converters.dac_mV_per_code
    k_ev = 0
    live = hashlib.sha256()  # the records of the live run: the open-loop replay must reproduce them
    for k in range(n_ticks):
        t = k * BENCH.controller.ts_s
        while k_ev < len(pending) and pending[k_ev][0] <= t + 1e-12:
            action = pending[k_ev][1]
            if isinstance(action, tuple):
                kind = {"pump": EV_PUMP, "orifice": EV_ORIFICE}[action[0]]
                plant.event(kind, *action[1:])
            else:
                for f in action:
                    link += f
            k_ev += 1
        if k % READBACK_EVERY_TICKS == READBACK_EVERY_TICKS - 1:
            link += P.encode_read_state()
        host = bytes(link[:LINK_BYTES_PER_TICK])
        del link[:LINK_BYTES_PER_TICK]
        adc = plant.sense()
        b.send(host)
        b.tick(*adc)
        live.update(fw.step(*adc, host))
        plant.advance(fw.tick_output() * mV_per_code)
    b.meta["in_loop_records_sha256"] = live.hexdigest()
    return b.build()


def closed_staircase() -> Stimulus:
    """The paper's staircase (Figs. 5-6): 0.8, 1.2, 1.6, 2.0 mL/mmHg at 100 mL, 45 s each,
    firmware in the loop with the nominal plant and sensor noise, read-backs at 8 Hz."""
    steps = [(45.0 * i, [P.encode_set_curve(sl, STAIRCASE_INTERCEPT_mL)])
             for i, sl in enumerate(STAIRCASE_SLOPES_mL_per_mmHg) if i]
    return _closed_loop("closed_staircase", closed_staircase.__doc__ or "", 180.0, steps, seed=5)


def closed_events() -> Stimulus:
    """Set-point changes (slope and intercept), disable and enable, integrator writes, the
    nonlinear curves (arctan, exponential) loaded as tables, a pump-rate change."""
    tabs = _curve_tables()
    sched: list[tuple[float, object]] = [
        (20.0, [P.encode_set_curve(1.2, 100.0)]),
        (35.0, [P.encode_set_curve(1.2, 80.0)]),
        (50.0, [P.encode_set_curve(1.2, 120.0)]),
        (65.0, [P.encode_set_enable(0)]),
        (70.0, [P.encode_set_enable(1)]),
        (80.0, [P.encode_set_integrator(400 << 19)]),
        (90.0, [P.encode_set_integrator(-(400 << 19))]),
        (100.0, [P.encode_set_integrator(0)]),
        (110.0, P.encode_table_load(tabs["arctan"])),
        (140.0, P.encode_table_load(tabs["exponential"])),
        (170.0, ("pump", 70.0, BENCH.loop.systole_fraction, BENCH.loop.stroke_volume_mL)),
        (190.0, [P.encode_set_curve(2.0, 100.0)]),
        (205.0, ("pump", BENCH.loop.pump_rate_bpm, BENCH.loop.systole_fraction, BENCH.loop.stroke_volume_mL)),
        (215.0, [P.encode_set_curve(0.8, 100.0)]),
        (225.0, [P.encode_set_enable(0)]),
        (227.0, [P.encode_set_enable(1)]),
    ]
    return _closed_loop("closed_events", closed_events.__doc__ or "", 240.0, sched, seed=11)


def closed_long() -> Stimulus:
    """The staircase up and down twice, 30 s a step (firmware in the loop, another noise seed)."""
    order = list(STAIRCASE_SLOPES_mL_per_mmHg) + list(STAIRCASE_SLOPES_mL_per_mmHg[-2::-1])
    order = order + order[1:]
    sched = [(30.0 * i, [P.encode_set_curve(sl, STAIRCASE_INTERCEPT_mL)]) for i, sl in enumerate(order) if i]
    return _closed_loop("closed_long", closed_long.__doc__ or "", 30.0 * len(order), sched, seed=23)


# ---- seeded random streams -------------------------------------------------------------

def _random_frame(rng: np.random.Generator, c: dict, tabs: dict) -> bytes:
    """A random request: mostly valid, some out of range, some malformed."""
    k = int(rng.integers(0, 16))
    if k == 0:
        return P.encode_set_curve(int(rng.integers(0, c["CK_SLOPE_MAX_Q4_12"] + 1)),
                                  int(rng.integers(0, c["CK_INTERCEPT_MAX_Q9_6"] + 1)), q=True)
    if k == 1:
        return P.encode_set_curve(float(rng.choice(STAIRCASE_SLOPES_mL_per_mmHg)), STAIRCASE_INTERCEPT_mL)
    if k == 2:
        return P.encode_set_enable(int(rng.random() < 0.85))
    if k == 3:
        lim = c["CK_INTEG_MAX_Q12_19"]
        return P.encode_set_integrator(int(rng.integers(-lim - 5, lim + 6)))
    if k == 4:
        return P.encode_read_state()
    if k == 5:
        return P.encode_read_table_entry(int(rng.integers(0, 70)))
    if k == 6:
        return b"".join(P.encode_table_load(tabs[str(rng.choice(["arctan", "exponential"]))]))
    if k == 7:
        return P.encode_table_entry(int(rng.integers(0, 66)), int(rng.integers(3000, 19400)))
    if k == 8:
        return P.encode_table_begin() if rng.random() < 0.5 else P.encode_table_commit()
    if k == 9:
        return P.encode_table_abort()
    if k == 10:  # bad CRC
        f = bytearray(_random_frame(rng, c, tabs)[:12] or P.encode_read_state())
        f[-1] ^= int(rng.integers(1, 256))
        return bytes(f)
    if k == 11:  # random LEN/CMD/payload with a correct CRC
        ln = int(rng.integers(0, 12))
        return _raw_frame(ln, int(rng.integers(0, 256)), rng.integers(0, 256, ln, dtype=np.uint8).tobytes())
    if k == 12:  # garbage
        return rng.integers(0, 256, int(rng.integers(1, 12)), dtype=np.uint8).tobytes()
    if k == 13:  # truncated
        f = _random_frame(rng, c, tabs)
        return f[:int(rng.integers(1, max(2, len(f))))]
    if k == 14:
        return P.encode_set_curve(int(rng.integers(0, 65536)), int(rng.integers(-32768, 32768)), q=True, check=False)
    return P.encode_set_enable(int(rng.integers(0, 4)))


def _walk(rng: np.random.Generator, n: int, start: int, sigma: float, p_jump: float,
          pull: float = 5e-4) -> np.ndarray:
    """A random walk with jumps; ``pull`` draws it back towards ``start`` (a stationary spread
    of about sigma / sqrt(2 pull), 60 codes), so after a jump to a rail (a sensor fault, where
    the firmware holds its safe output) it returns into the sensors' plausible range and the
    PI path keeps being exercised."""
    steps = np.round(rng.normal(0.0, sigma, n)).astype(np.int64)
    jumps = rng.random(n) < p_jump
    x = np.empty(n, dtype=np.int64)
    v = float(start)
    targets = rng.choice([0, 1, ADC_MAX - 1, ADC_MAX, -1], n)
    for t in range(n):
        if jumps[t]:
            v = float(rng.integers(0, ADC_MAX + 1)) if targets[t] < 0 else float(targets[t])
        v = min(float(ADC_MAX), max(0.0, v + float(steps[t]) + pull * (start - v)))
        x[t] = int(round(v))
    return x


def random_walk(n: int = 360_000, seed: int = 20120301) -> Stimulus:
    """Random walks on all three channels with jumps to rails and random codes, and
    occasional random host requests (mostly valid)."""
    rng = np.random.default_rng(seed)
    c, tabs = build_constants().as_dict(), _curve_tables()
    adc = np.stack([_walk(rng, n, adc_code(100.0, "fluid"), 2.0, 2e-4),
                    _walk(rng, n, adc_code(90.0, "air"), 1.5, 1e-4),
                    _walk(rng, n, adc_code(0.0, "deflection"), 2.0, 2e-4)], axis=1)
    b = StimulusBuilder({"set": "random_walk", "seed": seed, "description": random_walk.__doc__,
                         "generator": "golden.stimuli"})
    b.send(P.encode_set_enable(1))
    events = np.flatnonzero(rng.random(n) < 0.004)
    last = 0
    for t in events:
        b.ticks(adc[last:t])
        b.send(_random_frame(rng, c, tabs))
        last = int(t)
    b.ticks(adc[last:])
    return b.build()


def random_frames(n: int = 120_000, seed: int = 1984) -> Stimulus:
    """Uniformly random ADC codes every tick and a dense random mix of valid and malformed frames."""
    rng = np.random.default_rng(seed)
    c, tabs = build_constants().as_dict(), _curve_tables()
    adc = rng.integers(0, ADC_MAX + 1, (n, 3))
    b = StimulusBuilder({"set": "random_frames", "seed": seed, "description": random_frames.__doc__,
                         "generator": "golden.stimuli"})
    b.send(P.encode_set_enable(1))
    for t in range(n):
        if rng.random() < 0.15:
            b.send(_random_frame(rng, c, tabs))
        b.tick(*adc[t])
    return b.build()


def random_rails(n: int = 120_000, seed: int = 7) -> Stimulus:
    """Codes drawn from the rails, their neighbours, the over-pressure limit and random
    values, held for random spans."""
    rng = np.random.default_rng(seed)
    lim = overpressure_code()
    pool = np.array([0, 1, 2, 15, 16, 17, ADC_MAX - 16, ADC_MAX - 2, ADC_MAX - 1, ADC_MAX, lim - 1, lim, lim + 1])
    adc = np.empty((n, 3), dtype=np.int64)
    t = 0
    while t < n:
        span = int(rng.integers(1, 400))
        vals = [int(rng.choice(pool)) if rng.random() < 0.7 else int(rng.integers(0, ADC_MAX + 1)) for _ in range(3)]
        if rng.random() < 0.6:
            vals[1] = int(rng.integers(0, lim))  # mostly below the limit so the PI runs
        adc[t:t + span] = vals
        t += span
    b = StimulusBuilder({"set": "random_rails", "seed": seed, "description": random_rails.__doc__,
                         "generator": "golden.stimuli"})
    b.send(P.encode_set_enable(1))
    toggles = np.flatnonzero(rng.random(n) < 0.001)
    last = 0
    c = build_constants().as_dict()
    for t in toggles:
        b.ticks(adc[last:t])
        r = rng.random()
        b.send(P.encode_set_enable(int(rng.random() < 0.8)) if r < 0.5 else
               P.encode_set_integrator(int(rng.integers(-c["CK_INTEG_MAX_Q12_19"], c["CK_INTEG_MAX_Q12_19"] + 1))))
        last = int(t)
    b.ticks(adc[last:])
    return b.build()


@dataclass(frozen=True)
class SetSpec:
    name: str
    family: str  # "closed_loop" | "edge" | "random"
    build: Callable[[], Stimulus]


SETS: dict[str, SetSpec] = {s.name: s for s in (
    SetSpec("closed_staircase", "closed_loop", closed_staircase),
    SetSpec("closed_events", "closed_loop", closed_events),
    SetSpec("closed_long", "closed_loop", closed_long),
    SetSpec("edge_adc", "edge", edge_adc),
    SetSpec("edge_protocol", "edge", edge_protocol),
    SetSpec("edge_tables", "edge", edge_tables),
    SetSpec("random_walk", "random", random_walk),
    SetSpec("random_frames", "random", random_frames),
    SetSpec("random_rails", "random", random_rails),
)}


def build_set(name: str) -> Stimulus:
    from ref.errors import KitError

    if name not in SETS:
        raise KitError(f"unknown stimulus set (known: {', '.join(SETS)})", field="set", value=name)
    return SETS[name].build()

