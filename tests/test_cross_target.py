"""Cross-target checks: the same firmware sources on an ATmega2560 (simavr) and an STM8 (ucsim)
reproduce the host harness byte for byte; a difference is found and named; a 16-bit-int
target catches the classic missing (int32_t) cast that the host cannot see."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

import numpy as np
import pytest

from ref.errors import KitError
from tests.conftest import IN_CI, require_tool

pytestmark = pytest.mark.toolchain

AVR_TOOLS = ("avr-gcc", "simavr", "gcc")
SDCC_TOOLS = ("sdcc", "sstm8")


# --------------------------------------------------------------------------- helpers

def _stim_file(tmp_path: Path, name: str) -> Path:
    from golden import stimuli
    from golden.stimulus import CODEC_RAW, write_stimulus

    path = tmp_path / f"{name}.stim"
    write_stimulus(path, stimuli.build_set(name), codec=CODEC_RAW)
    return path


def _edge_names() -> list[str]:
    from golden import stimuli

    names = [n for n, s in stimuli.SETS.items() if s.family == "edge"]
    assert names, "golden.stimuli defines no edge-case set"
    return names


def _host_records(stim: Path) -> bytes:
    """The reference: FIRMWARE's own host harness (a different main than golden/targets/host)."""
    from golden import build

    return build.run_harness_raw(stim)[1]


def _closed_loop_stream(min_ticks: int) -> tuple[str, list[bytes]]:
    """At least ``min_ticks`` closed-loop ticks: committed stimulus files when present, else
    built from the generators."""
    from golden import cross, stimuli
    from golden.stimulus import tick_stream_bytes
    from verify.cross_target import load_sets, truncate_stream

    try:
        sets = [s for s in load_sets(cross.GOLDEN_DIR / "vectors") if s.family == "closed_loop"]
        streams = [(s.name, lambda s=s: cross.stimulus_stream(s.stimulus)) for s in sets]
    except KitError:
        streams = [(n, lambda spec=spec: tick_stream_bytes(spec.build()))
                   for n, spec in stimuli.SETS.items() if spec.family == "closed_loop"]
    assert streams, "no closed-loop stimulus set (family 'closed_loop') is defined"
    names, parts, ticks = [], [], 0
    for name, get in streams:
        st = get()
        part, n = truncate_stream(st, min_ticks - ticks)
        names.append(name)
        parts.append(part)
        ticks += n
        if ticks >= min_ticks:
            break
    assert ticks >= min_ticks, f"closed-loop sets hold only {ticks} ticks"
    # Each set starts from ck_init, so they are run one by one (concatenated outputs).
    return "+".join(names), parts


def _random_stream(n_ticks: int, seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    out = bytearray()
    for _ in range(n_ticks):
        out += struct.pack("<HHH", *(int(x) for x in rng.integers(0, 1024, 3)))
        if rng.random() < 0.02:
            host = bytes(rng.choice(list(b"EDZx"), int(rng.integers(1, 4))).astype(np.uint8))
            out += bytes([len(host)]) + host
        else:
            out += b"\0"
    return bytes(out)


# --------------------------------------------------------------------------- the runners

def test_missing_toolchain_names_tool_and_package(monkeypatch):
    from golden import cross

    real = shutil.which
    monkeypatch.setattr(cross.shutil, "which", lambda n: None if n in ("avr-gcc", "sstm8") else real(n))
    with pytest.raises(KitError) as e:
        cross.require_tools("avr")
    assert "avr-gcc" in str(e.value) and "gcc-avr" in str(e.value)
    with pytest.raises(KitError) as e:
        cross.run_on_target("sdcc", Path("whatever.stim"))
    assert "sstm8" in str(e.value) and "sdcc-ucsim" in str(e.value)
    with pytest.raises(KitError):
        cross.require_tools("pic18")


def test_selftest_core_identical_on_all_targets():
    """The runners' own stand-in core (no FIRMWARE code involved): host, AVR and STM8 agree."""
    require_tool(*AVR_TOOLS, *SDCC_TOOLS)
    from golden import cross

    stream = _random_stream(3_000, seed=5)
    src = cross.selftest_sources()
    host = cross.run_stream("host", stream, src)
    assert len(host) >= 3_000 * 7
    assert cross.run_stream("avr", stream, src) == host
    assert cross.run_stream("sdcc", stream, src) == host


def test_ucsim_early_quit_is_detected(monkeypatch):
    """With stdin at EOF ucsim quits at once with exit 0: the missing end marker must be caught."""
    require_tool(*SDCC_TOOLS)
    from golden import cross

    monkeypatch.setattr(cross, "UCSIM_COMMANDS", b"")
    with pytest.raises(cross.CrossTargetError, match="end marker"):
        cross.run_stream("sdcc", _random_stream(50, seed=1), cross.selftest_sources())


def test_avr_runner_refuses_a_stream_cut_inside_a_tick():
    require_tool(*AVR_TOOLS)
    from golden import cross

    stream = _random_stream(20, seed=2) + b"\x01\x02\x03"  # a tick header cut after 3 bytes
    with pytest.raises(cross.CrossTargetError, match="past the end"):
        cross.run_stream("avr", stream, cross.selftest_sources())


def test_avr_cycle_profile_is_sane():
    """Per-tick cycle counts: one per tick, positive, tick cost well inside the 32,000-cycle
    period, RX cost zero exactly on ticks that got no host bytes."""
    require_tool(*AVR_TOOLS)
    from golden import cross

    stream = _random_stream(500, seed=3)
    _, prof = cross.avr_cycle_profile(stream=stream, sources_override=cross.selftest_sources())
    assert len(prof.tick) == 500
    assert prof.tick.min() > 50 and prof.tick.max() < 32_000
    n_host, pos = [], 0
    while pos < len(stream):
        n_host.append(stream[pos + 6])
        pos += 7 + stream[pos + 6]
    got_bytes = np.asarray(n_host) > 0
    assert np.all((prof.rx_total > 0) == got_bytes)
    assert np.all(prof.rx_max_byte <= prof.rx_total)


# --------------------------------------------------------------------------- the real firmware

@pytest.mark.parametrize("name", ["edge_adc", "edge_protocol", "edge_tables"])
def test_avr_reproduces_host_on_edge_sets(tmp_path, name):
    require_tool(*AVR_TOOLS)
    from golden import cross

    assert name in _edge_names()
    stim = _stim_file(tmp_path, name)
    assert cross.run_on_target("avr", stim) == _host_records(stim)


def test_every_edge_set_is_covered():
    assert set(_edge_names()) <= {"edge_adc", "edge_protocol", "edge_tables"}, \
        "a new edge-case set: add it to the parametrized cross-target tests"


@pytest.mark.slow
def test_avr_reproduces_host_on_200k_closed_loop_ticks(tmp_path):
    require_tool(*AVR_TOOLS)
    from golden import build, cross
    from golden.stimulus import CODEC_RAW, parse_tick_stream, write_stimulus

    names, parts = _closed_loop_stream(200_000)
    total = 0
    for i, part in enumerate(parts):
        n = sum(1 for _ in _iter_ticks(part))
        stim = tmp_path / f"closed_{i}.stim"
        write_stimulus(stim, parse_tick_stream(part, n), codec=CODEC_RAW)
        expected = build.run_harness_raw(stim)[1]
        got = cross.run_stream("avr", part)
        assert got == expected, f"{names}: part {i} differs"
        total += n
    assert total >= 200_000


def _iter_ticks(stream: bytes):
    pos = 0
    while pos < len(stream):
        yield pos
        pos += 7 + stream[pos + 6]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["edge_adc", "edge_protocol", "edge_tables"])
def test_sdcc_reproduces_host_on_edge_sets(tmp_path, name):
    """STM8 under ucsim: ~1,000 ticks/s, so the edge-case sets only (35k ticks, 25-45 s)."""
    require_tool(*SDCC_TOOLS)
    from golden import cross

    assert name in _edge_names()
    stim = _stim_file(tmp_path, name)
    assert cross.run_on_target("sdcc", stim) == _host_records(stim)


def test_sdcc_image_fits_the_16_bit_code_space():
    require_tool(*SDCC_TOOLS)
    from golden import cross

    lo, hi = cross.stm8_image_extent(cross.build_target("sdcc"))
    assert cross.STM8_FLASH_START <= lo < hi <= cross.STM8_FLASH_END


# --------------------------------------------------------------------------- finding differences

def test_planted_difference_is_reported_at_its_tick_and_field(tmp_path):
    """Corrupt one byte of one field of one tick in the expected stream: the comparison must
    name exactly that tick and field, with both values read independently with struct."""
    require_tool(*AVR_TOOLS)
    from golden import cross
    from golden.vectors import FIELDS
    from verify.cross_target import first_difference, record_starts

    stim = _stim_file(tmp_path, "edge_protocol")
    got = cross.run_on_target("avr", stim)
    expected = bytearray(_host_records(stim))
    assert first_difference(bytes(expected), got) is None
    starts = record_starts(bytes(expected))
    offsets = {name: (off, dt) for name, dt, off in FIELDS}
    for tick, field in ((len(starts) // 2, "integ_q12_19"), (7, "dac"), (len(starts) - 1, "p_air_q9_6")):
        bad = bytearray(expected)
        off, dt = offsets[field]
        size = np.dtype(dt).itemsize
        pos = starts[tick] + off + size - 1  # the field's most significant byte
        bad[pos] ^= 0x40
        fmt = {"<u2": "<H", "<i2": "<h", "<i4": "<i", "u1": "<B"}[dt]
        want_exp = struct.unpack_from(fmt, bad, starts[tick] + off)[0]
        want_got = struct.unpack_from(fmt, got, starts[tick] + off)[0]
        d = first_difference(bytes(bad), got)
        assert d is not None and (d.tick, d.field) == (tick, field)
        assert (d.expected, d.got) == (want_exp, want_got)
    # A reply byte, and a target that stops early.
    from golden.vectors import RECORD_FIXED

    t_rep = next(t for t, s in enumerate(starts) if expected[s + RECORD_FIXED - 1] > 0)
    bad = bytearray(expected)
    bad[starts[t_rep] + RECORD_FIXED] ^= 0xFF
    d = first_difference(bytes(bad), got)
    assert (d.tick, d.field) == (t_rep, "replies")
    d = first_difference(bytes(expected), got[:starts[100]])
    assert (d.tick, d.field) == (100, "n_ticks")


def test_missing_int32_cast_shows_on_avr_not_on_host(tmp_path):
    """Remove the (int32_t) cast of the proportional term in a copy of the sources: the host
    build still matches the original host output, the AVR build (16-bit int) does not."""
    require_tool(*AVR_TOOLS)
    from golden import cross

    src = tmp_path / "golden"
    shutil.copytree(cross.GOLDEN_DIR / "firmware", src / "firmware")
    shutil.copytree(cross.GOLDEN_DIR / "harness", src / "harness")
    core = src / "firmware" / "src" / "ck_core.c"
    text = core.read_text()
    needle = "(int32_t)s->e_q9_6 * CK_KP_Q8_7"
    assert text.count(needle) == 1, "mutation site moved: update this test"
    core.write_text(text.replace(needle, "s->e_q9_6 * CK_KP_Q8_7"))

    stim = _stim_file(tmp_path, "edge_adc")
    reference = _host_records(stim)
    assert cross.run_on_target("host", stim) == reference
    assert cross.run_on_target("host", stim, src_dir=src) == reference
    mutated_avr = cross.run_on_target("avr", stim, src_dir=src)
    from verify.cross_target import first_difference, truncate_records, truncate_stream

    d = first_difference(reference, mutated_avr)
    assert d is not None and d.field in ("integ_q12_19", "dac"), d
    # The STM8 build (16-bit int too) sees it as well, on a short prefix (ucsim is slow).
    if IN_CI or all(shutil.which(t) for t in SDCC_TOOLS):  # CI: required, never silently left out
        stream, n = truncate_stream(cross.stimulus_stream(stim), d.tick + 50)
        d8 = first_difference(truncate_records(reference, n), cross.run_stream("sdcc", stream, src_dir=src))
        assert d8 is not None and d8.tick == d.tick, d8


def test_verify_target_reports_file_tick_and_field(tmp_path, capsys, monkeypatch):
    """End to end: a clean vectors folder passes (exit 0); the same with one edge-case vector
    file corrupted at one tick fails (exit 1) naming the file, the tick and the field."""
    require_tool(*AVR_TOOLS)
    import argparse
    import json

    from golden.vectors import write_vectors
    from verify import cross_target

    monkeypatch.setattr(cross_target, "AVR_MIN_CLOSED_LOOP_TICKS", 1_000)
    vdir = tmp_path / "vectors"
    vdir.mkdir()
    entries = []  # the layout of golden.manifest (only the keys verify reads)
    for name, family in (("edge_protocol", "edge"), ("edge_tables", "closed_loop")):
        stim = _stim_file(vdir, name)
        raw = _host_records(stim)
        write_vectors(vdir / f"{name}.vec", len(cross_target.record_starts(raw)), raw)
        entries.append({"name": name, "family": family, "stimulus": f"{name}.stim",
                        "vectors": f"{name}.vec"})
    (vdir / "manifest.json").write_text(json.dumps({"format": "compliance-golden-manifest/1",
                                                    "sets": entries}))
    args = argparse.Namespace(target="avr", vectors=str(vdir), quick=True)
    assert cross_target.verify_target(args) == 0
    out = capsys.readouterr().out
    assert out.count("PASS") == 2 and "FAIL" not in out

    raw = _host_records(vdir / "edge_protocol.stim")
    starts = cross_target.record_starts(raw)
    bad = bytearray(raw)
    bad[starts[300] + 0] ^= 0x01  # dac, low byte
    write_vectors(vdir / "edge_protocol.vec", len(starts), bytes(bad))
    assert cross_target.verify_target(args) == 1
    out = capsys.readouterr().out
    fail = [ln for ln in out.splitlines() if ln.startswith("FAIL")]
    assert len(fail) == 1 and "edge_protocol.vec" in fail[0]
    assert "tick 300" in fail[0] and "'dac'" in fail[0]


def test_avr_cycles_benchmark_quick_figures_are_consistent():
    """The benchmark's keys exist and hang together: the counted figure is worst tick + worst
    whole-frame RX work, a frame costs at least its costliest byte, the share is the count over
    16 MHz * 2 ms, and the period as delivered is no smaller than the worst tick alone."""
    require_tool(*AVR_TOOLS)
    from verify.benchmarks import avr_cycles

    r = avr_cycles.run(quick=True)
    assert r["avr_worst_cycles_per_tick"] == r["avr_worst_ck_tick_cycles"] + r["avr_worst_rx_frame_cycles"]
    assert r["avr_worst_rx_frame_cycles"] >= r["avr_worst_rx_byte_cycles"] or \
        r["avr_cycles_where"]["rx_byte"].split()[0] != "avr_worst_path"
    assert r["avr_tick_share"] == pytest.approx(r["avr_worst_cycles_per_tick"] / 32_000, abs=1e-4)
    assert r["avr_worst_period_as_delivered_cycles"] >= r["avr_worst_ck_tick_cycles"] > 500
    assert r["avr_worst_rx_byte_cycles"] > 0 and r["avr_cycles_ticks_measured"] > 1_000


def test_avr_volume_table_is_in_flash_within_pgm_read_word_reach():
    """The CK_FLASH hook works on AVR: ck_vol_table sits in program memory (below the 0x800000
    data-space offset of avr ELF files), inside the 64 KiB pgm_read_word reaches, whole."""
    require_tool(*AVR_TOOLS, "avr-nm")
    import subprocess

    from golden import cross
    from ref.datapath_constants import DEFAULT_FORMAT

    out = subprocess.run(["avr-nm", "-S", str(cross.build_target("avr"))], capture_output=True,
                         text=True, check=True).stdout
    rows = [ln.split() for ln in out.splitlines() if ln.endswith(" ck_vol_table")]
    assert len(rows) == 1, out
    addr, size = int(rows[0][0], 16), int(rows[0][1], 16)
    assert size == 2 * DEFAULT_FORMAT.vol_table_len
    assert addr + size <= 0x10000  # flash, and reachable by pgm_read_word


def test_stm8_size_check_refuses_an_image_past_the_16_bit_code_space(tmp_path):
    """SDCC's STM8 linker links a 36 KB table with exit 0 (toolchains.md); the build must refuse it."""
    require_tool(*SDCC_TOOLS)
    from golden import cross

    big = tmp_path / "big.c"
    big.write_text("#include <stdint.h>\nconst uint8_t ck_big_table[36000] = {1, 2, 3};\n")
    st = cross.selftest_sources()
    with pytest.raises(cross.CrossTargetError, match="outside the 16-bit code space"):
        cross.build_target("sdcc", cross.SourceSet(st.sources + (big,), st.include_dirs))
    lo, hi = cross.stm8_image_extent(cross.build_target("sdcc", st))  # the same core without it fits
    assert hi <= cross.STM8_FLASH_END
