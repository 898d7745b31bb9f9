"""Helpers the reader fuzz tests share (test_recording_fuzz, test_fuzz_readers): byte mutations and a read
time limit. Not a test module."""

from __future__ import annotations

import contextlib
import signal

from hypothesis import strategies as st

SECONDS_PER_READ = 5  # a hang is a failure, not a stuck suite

# tokens a text format chokes on, inserted whole
TEXT_TOKENS = (b"nan", b"inf", b"-", b",", b"\n", b'"', b"1e999", b"\x00", b"\xff", b" ", b"NA", b"{", b"}", b"0x1",
               b"\r")

_where = st.floats(0, 1, exclude_max=True)
byte_mutation = st.one_of(
    st.tuples(st.just("set"), _where, st.integers(0, 255)),
    st.tuples(st.just("xor"), _where, st.integers(1, 255)),
    st.tuples(st.just("truncate"), _where, st.just(0)),
    st.tuples(st.just("delete"), _where, st.integers(1, 64)),
    st.tuples(st.just("insert"), _where, st.binary(min_size=1, max_size=16)),
    st.tuples(st.just("insert"), _where, st.sampled_from(TEXT_TOKENS)),
)


def mutate(blob: bytes, muts: list) -> bytes:
    """``blob`` with each (kind, where, arg) of ``muts`` applied in turn at fraction ``where`` of its length."""
    b = bytearray(blob)
    for kind, where, arg in muts:
        k = min(int(where * len(b)), len(b) - 1) if b else 0  # where may round to the end: the last byte
        if kind == "set" and b:
            b[k] = arg
        elif kind == "xor" and b:
            b[k] ^= arg
        elif kind == "truncate":
            del b[k:]
        elif kind == "delete":
            del b[k:k + arg]
        elif kind == "insert":
            b[k:k] = arg
    return bytes(b)


@contextlib.contextmanager
def time_limit(seconds: int = SECONDS_PER_READ):
    """Raise TimeoutError in the block after ``seconds`` (SIGALRM: the main thread only)."""
    def on_alarm(signum, frame):
        raise TimeoutError(f"read took longer than {seconds} s (a hang)")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
