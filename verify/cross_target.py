"""`compliance golden verify --target avr|sdcc`: the 8-bit builds must reproduce the host vectors.

Runs the very firmware sources built for the ATmega2560 (simavr) or the
STM8S208 (SDCC + ucsim) on the committed stimulus sets and compares the
vector bytes with the committed host vectors byte for byte: AVR on every
edge-case set and at least ``AVR_MIN_CLOSED_LOOP_TICKS`` closed-loop ticks
(plus, unless ``--quick``, every other set), SDCC on the edge-case sets. One
verdict line per file; on a mismatch it names the file, the first differing
tick and field with both values, and the exit status is 1.

Never: rewrite vectors or decide what the right output is (the committed host
vectors are the reference; a target only agrees or not).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

from golden.vectors import RECORD_FIXED
from ref.errors import KitError

AVR_MIN_CLOSED_LOOP_TICKS = 200_000


@dataclass(frozen=True)
class Difference:
    """The first place two record streams part."""

    tick: int
    field: str
    expected: object
    got: object
    byte_offset: int

    def describe(self) -> str:
        return (f"first difference at tick {self.tick}, field '{self.field}': "
                f"host {self.expected!r}, target {self.got!r} (byte {self.byte_offset})")


def _field_at(offset_in_record: int) -> str:
    from golden.vectors import FIELDS

    sizes = {"<u2": 2, "<i2": 2, "<i4": 4, "u1": 1}
    for name, dtype, off in FIELDS:
        if off <= offset_in_record < off + sizes[dtype]:
            return name
    return "n" if offset_in_record == RECORD_FIXED - 1 else "replies"


def record_starts(raw: bytes) -> list[int]:
    """Byte offset of every record (stops at a truncated tail)."""
    starts, pos = [], 0
    while pos + RECORD_FIXED <= len(raw):
        starts.append(pos)
        pos += RECORD_FIXED + raw[pos + RECORD_FIXED - 1]
    return starts


def first_difference(expected: bytes, got: bytes) -> Difference | None:
    """None when the streams are byte-identical, else the first differing tick and field.

    Every record before the first differing byte is identical in both, so that
    byte lies in the same tick's record of both streams.
    """
    import numpy as np

    if expected == got:
        return None
    n = min(len(expected), len(got))
    a = np.frombuffer(expected, dtype=np.uint8, count=n)
    b = np.frombuffer(got, dtype=np.uint8, count=n)
    neq = np.flatnonzero(a != b)
    i = int(neq[0]) if len(neq) else n
    starts = record_starts(expected)
    if i >= len(expected):  # the host stream is a strict prefix: the target wrote more
        return Difference(len(starts), "n_ticks", len(starts), f"{len(record_starts(got))} (extra output)", i)
    t = int(np.searchsorted(np.asarray(starts), i, side="right") - 1)
    s = starts[t]
    if i >= len(got):
        return Difference(t, "n_ticks", len(starts), f"output ends at tick {t} (byte {len(got)})", i)
    rel = i - s
    fld = _field_at(rel)
    exp_v, got_v = _decode_value(expected, s, fld), _decode_value(got, s, fld)
    return Difference(t, fld, exp_v, got_v, i)


def _decode_value(raw: bytes, start: int, fld: str) -> object:
    import numpy as np
    from golden.vectors import FIELDS

    if fld == "n":
        return raw[start + RECORD_FIXED - 1] if start + RECORD_FIXED <= len(raw) else None
    if fld == "replies":
        if start + RECORD_FIXED > len(raw):
            return None
        n = raw[start + RECORD_FIXED - 1]
        return raw[start + RECORD_FIXED:start + RECORD_FIXED + n].hex(" ")
    for name, dtype, off in FIELDS:
        if name == fld:
            size = np.dtype(dtype).itemsize
            chunk = raw[start + off:start + off + size]
            return int(np.frombuffer(chunk, dtype=dtype)[0]) if len(chunk) == size else None
    return None


# --------------------------------------------------------------------------- the sets

@dataclass(frozen=True)
class VectorSet:
    name: str
    family: str  # "edge" | "closed_loop" | "random"
    stimulus: Path
    vectors: Path
    ticks: int | None = None  # as the manifest records it


def _family(name: str, info: dict) -> str:
    fam = info.get("family")
    if fam:
        return str(fam)
    try:
        from golden.stimuli import SETS

        if name in SETS:
            return SETS[name].family
    except ImportError:
        pass
    for prefix, fam in (("edge", "edge"), ("closed", "closed_loop"), ("random", "random")):
        if name.startswith(prefix):
            return fam
    return "other"


def _path_of(value: object, base: Path) -> Path | None:
    if isinstance(value, dict):
        value = value.get("path") or value.get("file")
    if not value:
        return None
    p = Path(str(value))
    for cand in (p, base / p, base.parent / p, base.parents[1] / p if len(base.parents) > 1 else p):
        if cand.is_file():
            return cand
    return base / p


def load_sets(vectors_dir: str | Path) -> list[VectorSet]:
    """The vector files named by ``manifest.json`` with their stimulus files and families."""
    vdir = Path(vectors_dir)
    repo = Path(__file__).resolve().parents[1]
    if not vdir.is_absolute() and not vdir.exists() and (repo / vdir).is_dir():
        vdir = repo / vdir  # the CLI default "golden/vectors" from outside the checkout
    mpath = vdir / "manifest.json"
    if not mpath.is_file():
        raise KitError("no manifest.json in the vectors folder (run `compliance golden capture`)",
                       file=mpath, field="manifest")
    try:
        manifest = json.loads(mpath.read_text())
    except (OSError, ValueError) as exc:
        raise KitError(f"unreadable manifest ({exc})", file=mpath) from exc
    entries = None
    for key in ("sets", "files", "vectors"):
        if isinstance(manifest, dict) and key in manifest:
            entries = manifest[key]
            break
    if entries is None:
        raise KitError("manifest lists no sets (expected a 'sets' or 'files' entry)", file=mpath,
                       field="sets")
    if isinstance(entries, dict):
        items: Iterable[tuple[str, dict]] = entries.items()
    else:
        items = ((str(e.get("name") or e.get("set")), e) for e in entries)
    sets = []
    for name, info in items:
        stim = _path_of(info.get("stimulus") or info.get("stimulus_path"), vdir)
        vec = _path_of(info.get("vectors") or info.get("vector_file") or info.get("file")
                       or info.get("path"), vdir)
        if stim is None or vec is None:
            raise KitError("manifest entry names no stimulus or vector file", file=mpath, field=name)
        ticks = info.get("ticks")
        sets.append(VectorSet(name, _family(name, info), stim, vec,
                              int(ticks) if isinstance(ticks, int) else None))
    return sets


def truncate_stream(stream: bytes, max_ticks: int) -> tuple[bytes, int]:
    """The first ``max_ticks`` tick records of a raw stimulus stream, and how many there are."""
    pos, t = 0, 0
    while pos < len(stream) and t < max_ticks:
        pos += 7 + stream[pos + 6]
        t += 1
    return stream[:pos], t


def truncate_records(raw: bytes, n_ticks: int) -> bytes:
    starts = record_starts(raw)
    return raw if n_ticks >= len(starts) else raw[:starts[n_ticks]]


def plan(target: str, sets: list[VectorSet], quick: bool = False) -> list[VectorSet]:
    """Which sets to run on ``target``, in order: SDCC the edge-case sets; AVR the
    edge-case sets, then the closed-loop ones, then (unless quick) every other set."""
    edge = [s for s in sets if s.family == "edge"]
    if target == "sdcc":
        return edge
    closed = [s for s in sets if s.family == "closed_loop"]
    rest = [s for s in sets if s.family not in ("edge", "closed_loop")]
    return edge + closed + ([] if quick else rest)


# --------------------------------------------------------------------------- running

@dataclass
class Verdict:
    name: str
    ticks: int
    seconds: float
    difference: Difference | None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.difference is None and self.error is None


def verify_one(target: str, vs: VectorSet, max_ticks: int | None = None,
               runner: Callable[[str, bytes], bytes] | None = None) -> Verdict:
    """Run one set on the target and compare with its committed host vectors."""
    from golden import cross
    from golden.vectors import read_raw_records

    t0 = time.perf_counter()
    stream = cross.stimulus_stream(vs.stimulus)
    n_exp, expected = read_raw_records(vs.vectors)
    n = n_exp
    if max_ticks is not None:
        stream, n = truncate_stream(stream, max_ticks)
        expected = truncate_records(expected, n)
    run = runner or (lambda tgt, st: cross.run_stream(tgt, st))  # type: ignore[return-value]
    try:
        got = run(target, stream)
    except cross.CrossTargetError as exc:
        return Verdict(vs.name, n, time.perf_counter() - t0, None, str(exc).splitlines()[0])
    return Verdict(vs.name, n, time.perf_counter() - t0, first_difference(expected, got))


def verify_target(args) -> int:
    """Entry point for `compliance golden verify`: ``args.target``, ``args.vectors``
    (folder holding the committed vectors and manifest.json), optional ``args.quick``
    and ``args.jobs`` (parallel simulator runs, default 2)."""
    from concurrent.futures import ThreadPoolExecutor

    from golden import cross

    target = getattr(args, "target", None)
    if target not in ("avr", "sdcc"):
        raise KitError("unknown target (choose avr or sdcc)", field="--target", value=target)
    cross.require_tools(target)
    sets = load_sets(args.vectors)
    quick = bool(getattr(args, "quick", False))
    jobs_n = max(1, int(getattr(args, "jobs", None) or 2))
    todo: list[tuple[VectorSet, int | None]] = []
    closed_ticks = 0
    for vs in plan(target, sets, quick):
        max_ticks = None
        if quick and vs.family == "closed_loop":  # just the 200,000 ticks the issue asks for
            if closed_ticks >= AVR_MIN_CLOSED_LOOP_TICKS:
                continue
            max_ticks = AVR_MIN_CLOSED_LOOP_TICKS - closed_ticks
        if vs.family == "closed_loop":
            closed_ticks += min(vs.ticks, max_ticks) if (vs.ticks and max_ticks) else (vs.ticks or max_ticks or 0)
        todo.append((vs, max_ticks))
    if not any(vs.family == "edge" for vs, _ in todo):
        raise KitError("the manifest has no edge-case set", file=Path(args.vectors) / "manifest.json",
                       field="family")
    t_all = time.perf_counter()
    image = cross.build_target(target)  # once, before the parallel runs

    def runner(tgt: str, stream: bytes) -> bytes:
        return cross.run_stream(tgt, stream, image=image)  # type: ignore[return-value]

    n_bad = 0
    closed_done = 0
    with ThreadPoolExecutor(max_workers=jobs_n) as pool:
        verdicts = pool.map(lambda job: verify_one(target, job[0], job[1], runner), todo)
        for (vs, _), v in zip(todo, verdicts):
            if vs.family == "closed_loop":
                closed_done += v.ticks
            if v.ok:
                print(f"PASS  {target}  {vs.vectors.name}  {v.ticks} ticks byte-identical  ({v.seconds:.1f} s)",
                      flush=True)
            else:
                n_bad += 1
                why = v.error or v.difference.describe()  # type: ignore[union-attr]
                print(f"FAIL  {target}  {vs.vectors}  {v.ticks} ticks: {why}", flush=True)
    short = target == "avr" and closed_done < AVR_MIN_CLOSED_LOOP_TICKS
    if short:
        print(f"FAIL  avr  only {closed_done} closed-loop ticks available; the check needs "
              f"{AVR_MIN_CLOSED_LOOP_TICKS}")
    print(f"{target}: {len(todo) - n_bad}/{len(todo)} files byte-identical, "
          f"{time.perf_counter() - t_all:.1f} s")
    return 1 if (n_bad or short) else 0
