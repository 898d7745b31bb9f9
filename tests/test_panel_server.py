"""The bench panel's server side: input validation, the frame gate, frames through the bit-exact model,
the 8 Hz read-back cadence, the HTTP layer's refusals."""

from __future__ import annotations

import http.client
import json
import math
import struct
import time

import numpy as np
import pytest
from hypothesis import given, settings, strategies as hst

from ref.bench_params import BENCH
from tests.conftest import require_tool
from verify.panel import inputs
from verify.panel.bench_sim import BenchSim, regression, valve_opening_pct


def _crc8_table() -> list[int]:
    """An independent CRC-8/SMBUS (poly 0x07) by table, to check the frames' CRC byte."""
    tab = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ 0x07) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        tab.append(c)
    return tab


_TAB = _crc8_table()


def _crc(data: bytes) -> int:
    c = 0
    for b in data:
        c = _TAB[c ^ b]
    return c


# ---- validation ------------------------------------------------------------------------------
@pytest.mark.parametrize("slope, intercept, field", [
    (-0.01, 100, "slope"), (5.0002, 100, "slope"), (1.0, -1, "intercept"), (1.0, 300.01, "intercept"),
    ("abc", 100, "slope"), ("", 100, "slope"), (None, 100, "slope"), (True, 100, "slope"),
    (float("nan"), 100, "slope"), (float("inf"), 100, "slope"), (1.0, "1e400", "intercept"),
    ([1], 100, "slope"), ("1" * 50, 100, "slope"),
])
def test_bad_curve_inputs_are_refused_with_the_field_named(slope, intercept, field):
    with pytest.raises(inputs.PanelInputError) as ei:
        inputs.curve_command(slope, intercept)
    assert ei.value.field == field
    assert field in ei.value.message


def test_edges_of_the_ranges_are_accepted_and_rounded_to_q_formats():
    lo = inputs.curve_command("0", "0").fields
    hi = inputs.curve_command(5.0, 300.0).fields
    assert lo == {"slope_q4_12": 0, "intercept_q9_6": 0}
    assert hi == {"slope_q4_12": 5 * 4096, "intercept_q9_6": 300 * 64}
    # 2.5 mV above the limit is out; the limit itself (+-2500 DAC codes) is in
    lim_mV = 2500 * 5000 / 4096
    assert inputs.integrator_command(lim_mV).fields["integ_q12_19"] == 2500 << 19
    with pytest.raises(inputs.PanelInputError):
        inputs.integrator_command(lim_mV + 0.01)
    for bad in ("2", 2, "yes", None):
        with pytest.raises(inputs.PanelInputError):
            inputs.enable_command(bad)
    with pytest.raises(inputs.PanelInputError):
        inputs.pump_setting(130, 80, 30)
    with pytest.raises(inputs.PanelInputError):
        inputs.orifice_setting(0)
    assert inputs.pump_setting("60", "70", "35") == {"rate_bpm": 60.0, "stroke_mL": 70.0, "systole_pct": 35.0}


@settings(max_examples=300, deadline=None)
@given(hst.floats(allow_nan=True, allow_infinity=True, width=64), hst.floats(-50, 400))
def test_any_curve_input_is_refused_or_encodes_exactly(slope, intercept):
    try:
        cmd = inputs.curve_command(slope, intercept)
    except inputs.PanelInputError:
        assert not (math.isfinite(slope) and 0 <= slope <= 5 and 0 <= intercept <= 300)
        return
    fr = cmd.frame
    # independent decode: SOF, LEN 4, CMD 1, payload, CRC
    assert fr[0] == 0xA5 and fr[1] == 4 and fr[2] == 0x01 and len(fr) == 8
    assert _crc(fr[1:7]) == fr[7]
    s_q, i_q = struct.unpack("<Hh", fr[3:7])
    assert 0 <= s_q <= 5 * 4096 and 0 <= i_q <= 300 * 64
    assert abs(s_q / 4096 - slope) <= 0.5 / 4096 + 1e-12
    assert abs(i_q / 64 - intercept) <= 0.5 / 64 + 1e-12


@settings(max_examples=200, deadline=None)
@given(hst.sampled_from(["curve", "enable", "integ", "read"]), hst.integers(0, 7), hst.integers(1, 255),
       hst.data())
def test_the_gate_refuses_any_corrupted_byte(kind, pos_seed, xor, data):
    cmd = {"curve": lambda: inputs.curve_command(data.draw(hst.floats(0, 5)), data.draw(hst.floats(0, 300))),
           "enable": lambda: inputs.enable_command(data.draw(hst.booleans())),
           "integ": lambda: inputs.integrator_command(data.draw(hst.floats(-3000, 3000))),
           "read": inputs.read_state_command}[kind]()
    fr = bytearray(cmd.frame)
    inputs.check_request_frame(bytes(fr))  # the good frame passes
    pos = pos_seed % len(fr)
    fr[pos] ^= xor
    with pytest.raises(ValueError):  # CRC-8 catches every error burst of <= 8 bits; SOF/LEN/CMD checks the rest
        inputs.check_request_frame(bytes(fr))


def test_the_gate_refuses_well_formed_but_out_of_range_frames():
    from golden import protocol as proto

    for fr in (proto.encode_set_curve(5 * 4096 + 1, 0, q=True, check=False),
               proto.encode_set_curve(0, -1, q=True, check=False),
               proto.frame(proto.CMD_SET_ENABLE, b"\x02"),
               proto.encode_set_integrator((2500 << 19) + 1),
               proto.encode_table_begin()):
        with pytest.raises(ValueError):
            inputs.check_request_frame(fr)


def test_valve_opening_is_signed_and_zero_in_the_dead_band():
    v = BENCH.valve
    assert valve_opening_pct(5000.0) == pytest.approx(100.0)
    assert valve_opening_pct(0.0) == pytest.approx(-100.0)
    assert valve_opening_pct(2407.5) == 0.0
    assert valve_opening_pct(v.deadband_hi_mV + 0.25 * (5000 - v.deadband_hi_mV)) == pytest.approx(25.0)
    assert valve_opening_pct(v.deadband_lo_mV / 2) == pytest.approx(-50.0)


def test_regression_recovers_a_known_line():
    p = np.linspace(50, 200, 40)
    b, a = regression(p, 3.0 + 1.25 * p)
    assert b == pytest.approx(1.25) and a == pytest.approx(3.0)
    assert math.isnan(regression(np.ones(5), np.arange(5.0))[0])


# ---- through the bit-exact model -------------------------------------------------------------
@pytest.fixture(scope="module")
def bench_run():
    """One synchronous 12 s run: enable, then a new curve at 4 s."""
    b = BenchSim(controller="model", seed=3, enable=True)
    b.run_ticks(2000)
    b.submit(inputs.curve_command(1.6, 100))
    b.run_ticks(4000)
    return b


def test_read_backs_come_at_8_hz_in_simulated_time(bench_run):
    rs = [f for f in bench_run.frame_log() if f["cmd"] == "READ_STATE"]
    ticks = np.array([f["tick"] for f in rs])
    gaps = np.diff(ticks)
    assert set(gaps.tolist()) <= {62, 63}  # 500 Hz / 8 Hz = 62.5 ticks
    assert len(rs) == pytest.approx(6000 / 62.5, abs=1)
    t = np.array([r["t_s"] for r in bench_run.readback_log()])
    assert np.mean(np.diff(t)) == pytest.approx(0.125, abs=0.002)


def test_a_curve_frame_round_trips_through_the_model(bench_run):
    sent = [f for f in bench_run.frame_log() if f["cmd"] == "SET_CURVE"]
    assert len(sent) == 1 and sent[0]["fields"] == {"slope_q4_12": round(1.6 * 4096), "intercept_q9_6": 6400}
    last = bench_run.latest
    assert last["slope"] == round(1.6 * 4096) / 4096 and last["intercept"] == 100.0 and last["curve_kind"] == 0
    assert last["enabled"]
    assert bench_run.counts["acks"] == 2 and bench_run.counts.get("naks", 0) == 0


def test_the_loop_follows_the_new_slope(bench_run):
    # independent of the server's fit: regress the read-backs of the last 4 beats
    rb = [r for r in bench_run.readback_log() if r["t_s"] >= 12.0 - 4 * 1.2]
    b, _ = regression(np.array([r["p_fluid_mmHg"] for r in rb]), np.array([r["v_mL"] for r in rb]))
    assert b == pytest.approx(1.6, abs=0.12)
    assert bench_run.fit()["all"]["slope"] == pytest.approx(1.6, abs=0.12)


def test_disable_puts_the_valve_at_its_closed_centre():
    b = BenchSim(seed=1, enable=True)
    b.run_ticks(600)
    b.submit(inputs.enable_command(False))
    b.run_ticks(200)
    centre_code = round(BENCH.controller.valve_centre_mV / BENCH.converters.dac_mV_per_code)
    assert not b.latest["enabled"] and b.latest["dac"] == centre_code and b.latest["valve_pct"] == 0.0


def test_a_nak_is_shown():
    """A frame the firmware refuses, sent around the panel's gate as a faulty host would, shows as a NAK."""
    from golden import protocol as proto

    b = BenchSim(seed=1)
    bad = inputs.Command(proto.encode_set_integrator((2500 << 19) + 1), "bad", {})
    with pytest.raises(ValueError):  # the panel itself never lets it through
        b.submit(bad)
    b.ctl.rx(bad.frame)  # straight into the controller, as a faulty host would
    b.run_ticks(70)
    assert b.counts["naks"] == 1
    assert any(m["level"] == "nak" and "out of range" in m["text"] for m in b.messages)


def test_the_plant_session_restarts_without_a_jump():
    b = BenchSim(seed=2, enable=True, restart_every_s=2.0, noise=False)
    b.run_ticks(3500)
    assert b.restarts >= 2
    v = np.array([r["v_mL"] for r in b.readback_log()])
    assert np.max(np.abs(np.diff(v))) < 40.0  # beats move V by ~30 mL per 125 ms at most; no jump on top
    assert b.fit()["all"]["slope"] == pytest.approx(0.8, abs=0.08)


def test_lockstep_model_and_firmware_agree_in_the_loop():
    require_tool("gcc")
    b = BenchSim(controller="lockstep", seed=4, enable=True)
    b.run_ticks(1000)
    b.submit(inputs.curve_command(2.0, 80))
    b.submit(inputs.integrator_command(-120.0))
    b.run_ticks(1500)
    assert b.ctl.ticks == 2500 and b.ctl.mismatches == 0
    assert b.latest["slope"] == 2.0


# ---- HTTP layer --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def server():
    from verify.panel.server import PanelServer

    b = BenchSim(seed=5, speed=1.0)
    b.run_ticks(1)
    srv = PanelServer(b, port=0).start()
    yield srv
    srv.stop()


def _req(srv, method, path, body=None, headers=None):
    c = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=5)
    h = {"Content-Type": "application/json"}
    h.update(headers or {})
    c.request(method, path, body=None if body is None else (body if isinstance(body, bytes) else json.dumps(body)),
              headers=h)
    r = c.getresponse()
    data = r.read()
    c.close()
    return r.status, data


def test_http_refuses_bad_requests_and_sends_no_frame(server):
    n0 = len([f for f in server.bench.frame_log() if f["cmd"] != "READ_STATE"])
    st, d = _req(server, "POST", "/api/curve", {"slope": "7.5", "intercept": 100})
    assert st == 400 and json.loads(d)["field"] == "slope"
    assert _req(server, "POST", "/api/curve", b"[1, 2]")[0] == 400
    assert _req(server, "POST", "/api/curve", b"not json")[0] == 400
    assert _req(server, "POST", "/api/curve", {"slope": 1}, {"Content-Type": "text/plain"})[0] == 415
    assert _req(server, "GET", "/api/state", headers={"Host": "attacker.example:80"})[0] == 403
    assert _req(server, "POST", "/api/curve", b"x" * 5000)[0] == 413
    assert _req(server, "GET", "/../../etc/passwd")[0] == 404
    time.sleep(0.3)
    assert len([f for f in server.bench.frame_log() if f["cmd"] != "READ_STATE"]) == n0


def test_http_state_and_commands(server):
    st, d = _req(server, "POST", "/api/enable", {"on": True})
    assert st == 200 and json.loads(d)["frame"] == "a5010201" + f"{_crc(bytes([1, 2, 1])):02x}"
    assert _req(server, "POST", "/api/pump", {"rate_bpm": 60, "stroke_mL": 70, "systole_pct": 30})[0] == 200
    t0 = time.monotonic()
    while time.monotonic() - t0 < 10:
        s = json.loads(_req(server, "GET", "/api/state")[1])
        if s["latest"] and s["latest"]["enabled"] and s["pump"]["rate_bpm"] == 60:
            break
        time.sleep(0.1)
    assert s["latest"]["enabled"] and s["pump"] == {"rate_bpm": 60.0, "stroke_mL": 70.0, "systole_pct": 30.0}
    # incremental fetch returns only newer read-backs
    s2 = json.loads(_req(server, "GET", f"/api/state?since={s['seq']}")[1])
    assert all(row[0] > s["seq"] for row in s2["graph"])
    lim = json.loads(_req(server, "GET", "/api/limits")[1])
    assert lim["slope"]["max"] == 5.0 and lim["intercept"]["max"] == 300.0


def test_the_real_time_thread_keeps_pace(server):
    s0 = json.loads(_req(server, "GET", "/api/state")[1])
    time.sleep(2.0)
    s1 = json.loads(_req(server, "GET", "/api/state")[1])
    dt_sim = s1["sim"]["t_s"] - s0["sim"]["t_s"]
    assert 0.3 * 2.0 < dt_sim < 2.0 * 1.25  # never ahead of the wall clock; behind only under heavy load
    n_rb = s1["seq"] - s0["seq"]
    assert n_rb == pytest.approx(dt_sim * 8, abs=2)


# ---- the command ---------------------------------------------------------------------------------
def test_panel_command_refuses_bad_arguments():
    from verify.cli import main

    assert main(["panel", "--port", "70000", "--no-browser"]) == 2
    assert main(["panel", "--speed", "0", "--no-browser"]) == 2


def _ignore_and_block_sigint() -> None:  # what a test runner or a background shell may hand down
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})


@pytest.mark.slow
@pytest.mark.parametrize("sig,inherited", [("SIGINT", None), ("SIGINT", _ignore_and_block_sigint),
                                           ("SIGTERM", None)])
def test_panel_command_serves_and_stops_cleanly_on_ctrl_c(sig, inherited):
    import os
    import re
    import signal
    import subprocess
    import sys
    import urllib.request

    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "verify.cli", "panel", "--port", "0", "--no-browser"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env,
                            preexec_fn=inherited)
    try:
        line = proc.stdout.readline()  # "compliance panel: serving http://127.0.0.1:PORT/ ..."
        m = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
        assert m, line
        with urllib.request.urlopen(f"http://127.0.0.1:{m.group(1)}/api/limits", timeout=10) as r:
            assert json.loads(r.read())["slope"]["max"] == 5.0
        with urllib.request.urlopen(f"http://127.0.0.1:{m.group(1)}/", timeout=10) as r:
            assert b"Compliance chamber" in r.read()
        proc.send_signal(getattr(signal, sig))
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_page_flag_names_are_the_protocols():
    """The page names status bits itself (no round trip for a constant): it must list exactly golden.protocol's."""
    import re
    from pathlib import Path

    from golden import protocol as P

    js = (Path(__file__).resolve().parents[1] / "verify" / "panel" / "static" / "panel.js").read_text()
    block = js[js.index("const FLAG_NAMES"):js.index("];", js.index("const FLAG_NAMES"))]
    pairs = {int(b): n for b, n in re.findall(r'\[(\d+), "([A-Z_]+)"\]', block)}
    assert pairs == P.FLAG_NAMES
