"""Host builds of the firmware: the harness executable, the ctypes shared library, running a stimulus.

Everything is built into ``golden/build/`` (gitignored) under a name keyed by
the sources, compiler and flags, written to a temporary name and renamed, and
serialised by an fcntl lock, so parallel test workers never see a half-built
file. ``FIRMWARE_SOURCES`` is the one list of C files every target compiles.

Never: writes outside ``golden/build/`` (apart from the caller's output path,
atomically), or hides a compiler warning (builds use -Werror).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path
from typing import Iterator, Sequence

from ref.errors import KitError

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE_DIR = ROOT / "golden" / "firmware"
HARNESS_DIR = ROOT / "golden" / "harness"
BUILD_DIR = ROOT / "golden" / "build"

# The firmware proper plus the portable record encoder: what every target compiles.
FIRMWARE_SOURCES: tuple[Path, ...] = (
    FIRMWARE_DIR / "src" / "ck_core.c",
    FIRMWARE_DIR / "src" / "ck_setpoint.c",
    FIRMWARE_DIR / "src" / "ck_protocol.c",
    FIRMWARE_DIR / "src" / "ck_tables.c",
    HARNESS_DIR / "ck_record.c",
)
FIRMWARE_HEADERS: tuple[Path, ...] = (
    FIRMWARE_DIR / "include" / "ck_core.h",
    FIRMWARE_DIR / "include" / "ck_protocol.h",
    FIRMWARE_DIR / "include" / "ck_params.h",
    FIRMWARE_DIR / "include" / "ck_port.h",
    HARNESS_DIR / "ck_record.h",
)
INCLUDE_DIRS: tuple[Path, ...] = (FIRMWARE_DIR / "include", HARNESS_DIR)
HARNESS_MAIN = HARNESS_DIR / "harness.c"
ACCESS_SOURCE = HARNESS_DIR / "ck_access.c"

WARN_FLAGS: tuple[str, ...] = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wconversion", "-Wsign-conversion",
                               "-Wshadow", "-Werror")
OPT_FLAGS: tuple[str, ...] = ("-O2",)
SANITIZE_FLAGS: tuple[str, ...] = ("-fsanitize=undefined,integer", "-fno-sanitize-recover=all", "-O1", "-g")


def require_compiler(compiler: str) -> str:
    path = shutil.which(compiler)
    if path is None:
        raise KitError(f"C compiler '{compiler}' not found on PATH (install it, e.g. apt-get install {compiler})",
                       field="compiler", value=compiler)
    return path


@lru_cache(maxsize=8)
def compiler_version(compiler: str) -> str:
    require_compiler(compiler)
    out = subprocess.run([compiler, "--version"], capture_output=True, text=True, check=False)
    return (out.stdout.splitlines() or ["unknown"])[0].strip()


def harness_flags(sanitize: bool = False, extra_flags: Sequence[str] = ()) -> list[str]:
    return [*WARN_FLAGS, *(SANITIZE_FLAGS if sanitize else OPT_FLAGS), *extra_flags]


def sources_digest(paths: Sequence[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


@contextlib.contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """An exclusive lock across processes: pytest-xdist workers build into one folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def rebase(paths: Sequence[Path], root: Path) -> list[Path]:
    """The same files under another checkout (a test's temporary copy)."""
    return [Path(root) / p.relative_to(ROOT) for p in paths]


def _compile(compiler: str, flags: Sequence[str], sources: Sequence[Path], out_name: str,
             root: Path = ROOT) -> Path:
    require_compiler(compiler)
    sources = rebase(sources, root)
    headers = rebase(FIRMWARE_HEADERS, root)
    include_dirs = rebase(INCLUDE_DIRS, root)
    key = hashlib.sha256("\0".join([compiler, compiler_version(compiler), *flags,
                                    sources_digest([*sources, *headers])]).encode()).hexdigest()[:16]
    target = BUILD_DIR / f"{out_name}-{key}"
    cmd = [compiler, *flags, *(f"-I{d}" for d in include_dirs), *map(str, sources)]
    return compile_once(target, cmd, BUILD_DIR / ".lock")


def compile_once(target: Path, cmd: Sequence[str], lock: Path) -> Path:
    """Run ``cmd -o TMP`` and move TMP to ``target``, once across processes: ``target`` names a
    hash of everything that goes in, so an existing one is current; a failed build leaves nothing."""
    if target.exists():
        return target
    with file_lock(lock):
        if target.exists():
            return target
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
        os.close(fd)
        full = [*map(str, cmd), "-o", tmp]
        proc = subprocess.run(full, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            os.unlink(tmp)
            raise RuntimeError(f"{full[0]} failed ({proc.returncode}):\n{' '.join(full)}\n{proc.stderr}")
        os.chmod(tmp, 0o755)
        os.replace(tmp, target)
    return target


def build_harness(compiler: str = "gcc", extra_flags: Sequence[str] = (), sanitize: bool = False,
                  root: Path = ROOT) -> Path:
    """The host harness executable (``harness STIM VECT``), built once per sources/compiler/flags
    (``root``: build the sources of another checkout, e.g. a test's copy)."""
    if sanitize and compiler == "gcc":
        compiler = "clang"  # the -fsanitize=integer group is clang's
    flags = harness_flags(sanitize, extra_flags)
    return _compile(compiler, flags, [*FIRMWARE_SOURCES, HARNESS_MAIN],
                    f"harness-{compiler}{'-ubsan' if sanitize else ''}", root)


def build_shared_lib(compiler: str = "gcc", extra_flags: Sequence[str] = ()) -> Path:
    """A shared library exposing ck_init, ck_tick, ck_rx_byte, ck_tx_pop, ck_record_encode,
    ck_state_size and the read-outs of harness/ck_access.c, for ctypes."""
    flags = [*WARN_FLAGS, *OPT_FLAGS, "-fPIC", "-shared", *extra_flags]
    return _compile(compiler, flags, [*FIRMWARE_SOURCES, ACCESS_SOURCE], f"libck-{compiler}.so")


def run_harness_raw(stim_path: str | Path, exe: Path | None = None) -> tuple[int, bytes]:
    """Run a stimulus file through the harness: (n_ticks, record stream). KitError on bad input."""
    from golden.stimulus import raw_file_bytes
    from golden.vectors import read_raw_records

    stim_path = Path(stim_path)
    exe = exe or build_harness()
    raw_stim = raw_file_bytes(stim_path)  # KitError on a bad header or codec
    BUILD_DIR.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=BUILD_DIR, prefix=".run-") as td:
        s_tmp, v_tmp = Path(td) / "stim.bin", Path(td) / "vect.bin"
        s_tmp.write_bytes(raw_stim)
        proc = subprocess.run([str(exe), str(s_tmp), str(v_tmp)], capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            msg = (proc.stderr.strip() or f"exit {proc.returncode}").replace(str(s_tmp), str(stim_path))
            if "runtime error" in msg:
                raise RuntimeError(f"{exe.name} on {stim_path}: sanitizer report:\n{msg}")
            raise KitError(msg, file=stim_path, field="harness")
        return read_raw_records(v_tmp)


def run_harness(stim_path: str | Path, out_path: str | Path, exe: Path | None = None,
                meta: dict | None = None, codec: int | None = None) -> Path:
    """Run a stimulus file and write its vector file atomically (lzma unless ``codec``)."""
    from golden.vectors import CODEC_LZMA, write_vectors

    n_ticks, raw = run_harness_raw(stim_path, exe)
    return write_vectors(out_path, n_ticks, raw, meta, CODEC_LZMA if codec is None else codec)


class Firmware:
    """The host-built firmware through ctypes: one ck_state_t, the C API of C_API.md.

    ``step`` is what a target main does per tick: deliver the host bytes, tick,
    encode the record (popping the replies).
    """

    def __init__(self, lib_path: Path | None = None) -> None:
        import ctypes

        self._ct = ctypes
        lib = ctypes.CDLL(str(lib_path or build_shared_lib()))
        vp, u8, u16, i16 = ctypes.c_void_p, ctypes.c_uint8, ctypes.c_uint16, ctypes.c_int16
        for name, res, args in (("ck_init", None, [vp]), ("ck_tick", u16, [vp, u16, u16, u16]),
                                ("ck_rx_byte", None, [vp, u8]), ("ck_tx_pop", u8, [vp, ctypes.POINTER(u8)]),
                                ("ck_record_encode", u16, [vp, ctypes.c_char_p]), ("ck_state_size", u16, []),
                                ("ck_sp_table_entry", i16, [vp, u8, u8]), ("ck_state_byte", u8, [vp, u8]),
                                ("ck_vol_table_entry", u16, [u8]), ("ck_tx_count", u8, [vp]),
                                ("ck_code_to_p_q9_6", i16, [u16])):
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = res, args
        self.lib = lib
        self.state = ctypes.create_string_buffer(lib.ck_state_size())
        self._rec = ctypes.create_string_buffer(512)
        self._last_dac = 0
        lib.ck_init(self.state)

    def init(self) -> None:
        self.lib.ck_init(self.state)

    def send(self, data: bytes) -> None:
        for b in data:
            self.lib.ck_rx_byte(self.state, b)

    def tick(self, adc_fluid: int, adc_air: int, adc_defl: int) -> int:
        self._last_dac = int(self.lib.ck_tick(self.state, adc_fluid, adc_air, adc_defl))
        return self._last_dac

    def tick_output(self) -> int:
        """The DAC code the last tick returned."""
        return self._last_dac

    def record(self) -> bytes:
        n = self.lib.ck_record_encode(self.state, self._rec)
        return self._rec.raw[:n]

    def step(self, adc_fluid: int, adc_air: int, adc_defl: int, host: bytes = b"") -> bytes:
        self.send(host)
        self.tick(adc_fluid, adc_air, adc_defl)
        return self.record()

    def pop_replies(self) -> bytes:
        out = bytearray()
        b = self._ct.c_uint8()
        while self.lib.ck_tx_pop(self.state, self._ct.byref(b)):
            out.append(b.value)
        return bytes(out)

    def sp_table(self, staging: bool = False) -> list[int]:
        return [int(self.lib.ck_sp_table_entry(self.state, 1 if staging else 0, j)) for j in range(65)]

    def field(self, name: str) -> int:
        idx = ("enabled", "sp_pending", "load_open", "load_count", "curve_kind", "rx_state", "tx_lost",
               "rx_age_ticks", "fault").index(name)
        return int(self.lib.ck_state_byte(self.state, idx))

    def snapshot(self) -> bytes:
        """The whole state's bytes (for changes-nothing checks)."""
        return self.state.raw
