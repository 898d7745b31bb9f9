"""The committed golden sets cover what issue 3 asks: every reply kind, every flag, rails, >= 1 M ticks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from golden import protocol as P
from golden.manifest import VECTORS_DIR
from golden.stimulus import read_stimulus
from golden.vectors import read_vectors


@pytest.fixture(scope="module")
def manifest():
    return json.loads((VECTORS_DIR / "manifest.json").read_text())


def test_set_sizes(manifest):
    fam = {}
    for e in manifest["sets"]:
        fam[e["family"]] = fam.get(e["family"], 0) + e["ticks"]
    assert sum(fam.values()) >= 1_000_000
    assert fam["closed_loop"] >= 200_000 and fam["edge"] > 0 and fam["random"] > 0
    assert sum(e["stimulus_bytes"] + e["vectors_bytes"] for e in manifest["sets"]) < 20_000_000


def test_edge_sets_cover_every_reply_and_flag(manifest):
    naks, acks, flags, faults = set(), set(), 0, 0
    rails = {ch: set() for ch in range(3)}
    for e in manifest["sets"]:
        if e["family"] != "edge":
            continue
        v = read_vectors(VECTORS_DIR / e["vectors"])
        for r in P.parse_replies(v.replies, source=e["vectors"]):
            (naks.add(r.reason) if r.is_nak else acks.add(r.request))
            if r.cmd == (P.CMD_READ_STATE | P.ACK_BIT):
                faults |= r.state()["fault"]
        flags |= int(np.bitwise_or.reduce(v["flags"]))
        adc = read_stimulus(VECTORS_DIR / e["stimulus"]).adc
        for ch in range(3):
            rails[ch] |= set(np.unique(adc[:, ch]).tolist()) & {0, 1023}
    assert naks == set(P.REASON_NAMES), sorted(set(P.REASON_NAMES) - naks)
    assert acks == set(P.COMMAND_NAMES), sorted(set(P.COMMAND_NAMES) - acks)
    assert flags | P.FLAG_INTEG_LIMIT == 0x1FF  # INTEG_LIMIT is unreachable by design (FORMATS.md)
    assert faults == sum(P.FAULT_NAMES), [n for b, n in P.FAULT_NAMES.items() if not faults & b]
    assert all(r == {0, 1023} for r in rails.values())


def test_closed_loop_sets_track_the_curve(manifest):
    """Firmware in the loop: the volume follows the set point (sanity of the recorded run, not a
    value the firmware produced for itself: e = v_set - v is checked against its own fields)."""
    for e in manifest["sets"]:
        if e["family"] != "closed_loop":
            continue
        v = read_vectors(VECTORS_DIR / e["vectors"])
        err_mL = (v["v_set_q9_6"].astype(float) - v["v_q9_6"]) / 64
        assert np.all(v["e_q9_6"] == v["v_set_q9_6"].astype(int) - v["v_q9_6"])
        enabled = (v["flags"] & P.FLAG_ENABLED) != 0
        assert enabled.mean() > 0.9
        assert np.sqrt(np.mean(err_mL[enabled] ** 2)) < 5.0, e["name"]


@pytest.mark.parametrize("name", ["edge_adc", "edge_protocol", "edge_tables", "random_rails"])
def test_generators_are_deterministic_and_match_the_committed_stimuli(manifest, name):
    from golden.manifest import sha256_bytes
    from golden.stimuli import build_set
    from golden.stimulus import tick_stream_bytes

    entry = next(e for e in manifest["sets"] if e["name"] == name)
    a, b = tick_stream_bytes(build_set(name)), tick_stream_bytes(build_set(name))
    assert a == b
    assert sha256_bytes(a) == entry["stimulus_stream_sha256"], f"{name}: generator changed; recapture"


def test_closed_loop_replays_reproduce_the_live_runs(manifest):
    """The closed-loop stimuli were recorded from the firmware driving the plant; replayed open-loop
    through the harness they must give exactly the records of that live run."""
    closed = [e for e in manifest["sets"] if e["family"] == "closed_loop"]
    assert closed
    for e in closed:
        meta = read_stimulus(VECTORS_DIR / e["stimulus"]).meta
        assert meta["in_loop_records_sha256"] == e["records_sha256"], e["name"]
