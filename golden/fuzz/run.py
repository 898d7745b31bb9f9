"""Build and run the libFuzzer harnesses; parse libFuzzer's final statistics.

``python -m golden.fuzz.run fuzz_protocol --runs 500000 --max-len 512`` builds the harness
with clang (``-fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all``, plus clang's
``integer`` group as the firmware's own sanitizer build uses), runs it for N executions on a
scratch copy of the committed seed corpus (new units go to a temporary directory, or to
``--keep-corpus DIR``), prints the figures and exits non-zero on any crash, sanitizer report
or trapped invariant. Builds go to ``golden/build/fuzz/`` under a name keyed by the sources and
flags, written to a temporary name and renamed under an fcntl lock (parallel test workers).

Never: writes into the committed corpus, or reports a run as clean when libFuzzer did not
finish its N executions.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from golden.build import (BUILD_DIR, FIRMWARE_HEADERS, FIRMWARE_SOURCES, INCLUDE_DIRS, ROOT, compile_once, rebase,
                          require_compiler)

FUZZ_DIR = Path(__file__).resolve().parent
CORPUS_DIR = FUZZ_DIR / "corpus"
HARNESSES = ("fuzz_protocol", "fuzz_tick")
FUZZ_FLAGS: tuple[str, ...] = ("-std=c99", "-Wall", "-Wextra", "-Wconversion", "-Wsign-conversion", "-Werror",
                               "-g", "-O2", "-fsanitize=fuzzer,address,undefined,integer",
                               "-fno-sanitize-recover=all")
# Any of these in libFuzzer's output means a failure even if the exit code were 0.
FAILURE_MARKERS = ("ERROR: AddressSanitizer", "ERROR: LeakSanitizer", "runtime error:", "deadly signal",
                   "ERROR: libFuzzer", "SUMMARY: UndefinedBehaviorSanitizer", "SUMMARY: AddressSanitizer")


@dataclass
class FuzzResult:
    harness: str
    runs_requested: int
    execs: int = 0
    seconds: float = 0.0
    cov: int = 0  # edges covered (libFuzzer "cov:")
    features: int = 0  # libFuzzer "ft:"
    corpus_units: int = 0  # units in the in-memory corpus at the end
    new_units: int = 0
    crashes: int = 0  # crash/leak/timeout/oom artifacts plus sanitizer reports
    returncode: int = 0
    failures: list[str] = field(default_factory=list)
    log_tail: str = ""

    @property
    def ok(self) -> bool:
        return self.returncode == 0 and self.crashes == 0 and self.execs >= self.runs_requested

    def summary(self) -> str:
        return (f"{self.harness}: {self.execs} execs in {self.seconds:.1f} s "
                f"({self.execs / max(self.seconds, 1e-9):.0f}/s), cov {self.cov}, ft {self.features}, "
                f"corpus {self.corpus_units} units (+{self.new_units}), crashes {self.crashes}, "
                f"exit {self.returncode}")


def build(harness: str, compiler: str = "clang", root: Path = ROOT) -> Path:
    """The libFuzzer executable of ``harness`` (built once per sources and flags); ``root``:
    the sources of another checkout (a test's mutated copy)."""
    if harness not in HARNESSES:
        raise ValueError(f"unknown harness {harness!r}; expected one of {HARNESSES}")
    require_compiler(compiler)
    sources = rebase([*FIRMWARE_SOURCES, FUZZ_DIR / f"{harness}.c"], root)
    deps = [*sources, *rebase([*FIRMWARE_HEADERS, FUZZ_DIR / "fuzz_common.h"], root)]
    h = hashlib.sha256("\0".join([compiler, *FUZZ_FLAGS]).encode())
    for p in deps:
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    target = BUILD_DIR / "fuzz" / f"{harness}-{h.hexdigest()[:16]}"
    cmd = [compiler, *FUZZ_FLAGS, *(f"-I{d}" for d in rebase(INCLUDE_DIRS, root)), *map(str, sources)]
    return compile_once(target, cmd, BUILD_DIR / ".fuzz.lock")


_STATUS = re.compile(r"^#(\d+)\s+\w+\s+cov: (\d+) ft: (\d+) corp: (\d+)/", re.M)
_STAT = re.compile(r"^stat::(\w+):\s+(\d+)", re.M)


def parse_log(log: str, result: FuzzResult) -> FuzzResult:
    """Fill ``result`` from libFuzzer's output (status lines and -print_final_stats)."""
    status = _STATUS.findall(log)
    if status:
        last = status[-1]
        result.cov, result.features, result.corpus_units = int(last[1]), int(last[2]), int(last[3])
    stats = {k: int(v) for k, v in _STAT.findall(log)}
    result.execs = stats.get("number_of_executed_units", 0)
    result.new_units = stats.get("new_units_added", 0)
    result.failures = [m for m in FAILURE_MARKERS if m in log]
    return result


def rss_limit_mb(budget_mb: int = 1024) -> int:
    """libFuzzer's out-of-memory limit: ``budget_mb`` above the peak RSS the fuzzer starts with.

    libFuzzer checks getrusage's ru_maxrss, and Linux carries a process's peak RSS across
    fork and execve: a fuzzer started from a Python process that has peaked at 1 GB (a test
    worker after a large test) would report 1 GB before its first input. So the limit is
    this process's own peak plus the budget, and a fuzzer's growth is what is limited."""
    import resource

    return budget_mb + int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024)


def run(harness: str, runs: int, max_len: int = 512, seed: int = 1, keep_corpus: Path | None = None,
        extra_args: Sequence[str] = (), max_total_time: int | None = None, root: Path = ROOT) -> FuzzResult:
    """Run ``harness`` for ``runs`` executions (or ``max_total_time`` seconds when given)."""
    exe = build(harness, root=root)
    result = FuzzResult(harness=harness, runs_requested=0 if max_total_time else runs)
    with tempfile.TemporaryDirectory(prefix=f"ck-{harness}-") as td:
        work = Path(keep_corpus) if keep_corpus else Path(td) / "corpus"
        work.mkdir(parents=True, exist_ok=True)
        artifacts = Path(td) / "artifacts"
        artifacts.mkdir()
        limit = [f"-max_total_time={max_total_time}"] if max_total_time else [f"-runs={runs}"]
        cmd = [str(exe), *limit, f"-max_len={max_len}", f"-seed={seed}", "-print_final_stats=1",
               "-timeout=10", f"-rss_limit_mb={rss_limit_mb()}", f"-artifact_prefix={artifacts}/", *extra_args,
               str(work), str(CORPUS_DIR / harness)]
        env = dict(os.environ, ASAN_OPTIONS="abort_on_error=0:detect_leaks=1",
                   UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
        t0 = time.monotonic()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env)
        result.seconds = time.monotonic() - t0
        log = proc.stdout + proc.stderr
        parse_log(log, result)
        result.returncode = proc.returncode
        saved = sorted(artifacts.iterdir())
        result.crashes = len(saved) + (1 if result.failures and not saved else 0)
        result.log_tail = "\n".join(log.splitlines()[-40:])
        if saved:
            keep = BUILD_DIR / "fuzz" / "artifacts"
            keep.mkdir(parents=True, exist_ok=True)
            for a in saved:
                shutil.copy2(a, keep / a.name)
            result.log_tail += f"\nartifacts copied to {keep}: {[a.name for a in saved]}"
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m golden.fuzz.run", description=__doc__.splitlines()[0])
    ap.add_argument("harness", choices=HARNESSES)
    ap.add_argument("--runs", type=int, default=500_000)
    ap.add_argument("--max-len", type=int, default=512)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--time", type=int, default=None, help="run for this many seconds instead of --runs")
    ap.add_argument("--keep-corpus", type=Path, default=None, help="write new corpus units here")
    args = ap.parse_args(argv)
    res = run(args.harness, args.runs, args.max_len, args.seed, args.keep_corpus, max_total_time=args.time)
    print(res.summary())
    if not res.ok:
        print(res.log_tail, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
