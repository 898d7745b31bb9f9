"""Stimulus files: per tick the three ADC codes and the host bytes delivered before it.

Layout (golden/vectors/FORMAT.md): a 24-byte header (magic ``CKSTIM``, u16
version 1, u8 codec, u8 0, u16 0, u32 n_ticks, u32 stream_len, u32 meta_len), UTF-8
JSON metadata, then the tick stream -- per tick ``u16 adc_fluid, u16 adc_air,
u16 adc_defl, u8 n, n host bytes`` (little-endian) -- raw (codec 0), zlib (1)
or lzma/xz (2). The C harness reads codec 0; ``golden.build.run_harness``
hands it a raw copy.

Never: runs the firmware, or writes a file other than atomically.
"""

from __future__ import annotations

import json
import lzma
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ref.errors import KitError
from ref.user_values import parse_json_text, short_value

MAGIC = b"CKSTIM"
VERSION = 1
HEADER = struct.Struct("<6sHBBHIII")  # 24 bytes
CODEC_RAW, CODEC_ZLIB, CODEC_LZMA = 0, 1, 2
ADC_MAX = 1023
CHANNELS = ("adc_fluid", "adc_air", "adc_defl")


@dataclass
class Stimulus:
    """``adc``: (n, 3) uint16 codes; host bytes of tick t are ``host[host_offsets[t]:host_offsets[t+1]]``."""

    adc: np.ndarray
    host_offsets: np.ndarray  # int64, n+1
    host: bytes
    meta: dict = field(default_factory=dict)

    @property
    def n_ticks(self) -> int:
        return int(self.adc.shape[0])

    def host_bytes(self, t: int) -> bytes:
        return self.host[int(self.host_offsets[t]):int(self.host_offsets[t + 1])]


def validate(stim: Stimulus, source: str = "stimulus") -> None:
    adc = np.asarray(stim.adc)
    if adc.ndim != 2 or adc.shape[1] != 3:
        raise KitError("ADC codes must be an (n, 3) array", file=source, field="adc", value=adc.shape)
    if adc.size and (adc.min() < 0 or adc.max() > ADC_MAX):
        bad = np.argwhere((adc < 0) | (adc > ADC_MAX))[0]
        raise KitError(f"ADC code outside 0..{ADC_MAX}", file=source, row=int(bad[0]), field=CHANNELS[bad[1]],
                       value=int(adc[bad[0], bad[1]]))
    n = np.diff(np.asarray(stim.host_offsets))
    if len(n) != adc.shape[0] or (len(n) and (n.min() < 0 or n.max() > 255)):
        raise KitError("host bytes per tick must be 0..255", file=source, field="host_offsets")
    if int(stim.host_offsets[-1]) != len(stim.host):
        raise KitError("host offsets do not match the host bytes", file=source, field="host")


def tick_stream_bytes(stim: Stimulus) -> bytes:
    """The raw per-tick stream a target main reads (no file header)."""
    validate(stim)
    n_t = stim.n_ticks
    n_host = np.diff(stim.host_offsets).astype(np.int64)
    starts = np.zeros(n_t + 1, dtype=np.int64)
    np.cumsum(7 + n_host, out=starts[1:])
    out = np.zeros(int(starts[-1]), dtype=np.uint8)
    adc = stim.adc.astype(np.uint16)
    for c in range(3):
        out[starts[:-1] + 2 * c] = adc[:, c] & 0xFF
        out[starts[:-1] + 2 * c + 1] = adc[:, c] >> 8
    out[starts[:-1] + 6] = n_host
    host = np.frombuffer(stim.host, dtype=np.uint8)
    for t in np.flatnonzero(n_host):
        a = int(stim.host_offsets[t])
        out[starts[t] + 7:starts[t + 1]] = host[a:a + int(n_host[t])]
    return out.tobytes()


def parse_tick_stream(raw: bytes, n_ticks: int, source: str = "stimulus") -> Stimulus:
    """Inverse of tick_stream_bytes; KitError naming the tick and field on a defect."""
    if n_ticks > len(raw) // MIN_TICK_BYTES + 1:  # refuse before allocating; small defects named below
        raise KitError(f"header claims {n_ticks} ticks but the stream holds at most {len(raw) // MIN_TICK_BYTES}",
                       file=source, field="n_ticks", value=n_ticks)
    buf = np.frombuffer(raw, dtype=np.uint8)
    starts = np.empty(n_ticks, dtype=np.int64)
    pos, end = 0, len(raw)
    for t in range(n_ticks):
        if end - pos < 7:
            raise KitError("truncated tick record", file=source, row=t, field="adc_fluid", value=end - pos)
        starts[t] = pos
        pos += 7 + raw[pos + 6]
    if pos > end:
        raise KitError("truncated: fewer host bytes than n", file=source, row=n_ticks - 1, field="host_bytes")
    if pos != end:
        raise KitError("bytes left after the last tick", file=source, row=n_ticks, field="n_ticks", value=end - pos)
    adc = np.empty((n_ticks, 3), dtype=np.uint16)
    for c in range(3):
        adc[:, c] = buf[starts + 2 * c].astype(np.uint16) | (buf[starts + 2 * c + 1].astype(np.uint16) << 8)
    bad = np.argwhere(adc > ADC_MAX)
    if len(bad):
        t, c = int(bad[0][0]), int(bad[0][1])
        raise KitError(f"ADC code above {ADC_MAX}", file=source, row=t, field=CHANNELS[c], value=int(adc[t, c]))
    n_host = buf[starts + 6].astype(np.int64) if n_ticks else np.zeros(0, np.int64)
    offsets = np.zeros(n_ticks + 1, dtype=np.int64)
    np.cumsum(n_host, out=offsets[1:])
    host = bytearray()
    for t in np.flatnonzero(n_host):
        host += raw[starts[t] + 7:starts[t] + 7 + n_host[t]]
    return Stimulus(adc=adc, host_offsets=offsets, host=bytes(host))


def _compress(raw: bytes, codec: int) -> bytes:
    if codec == CODEC_RAW:
        return raw
    if codec == CODEC_ZLIB:
        return zlib.compress(raw, 9)
    if codec == CODEC_LZMA:
        return lzma.compress(raw, preset=9 | lzma.PRESET_EXTREME)
    raise KitError("unknown codec", field="codec", value=codec)


# Refuse absurd headers before allocating: 512 MiB holds a 70-million-tick stimulus.
MAX_STREAM_BYTES = 512 << 20
MIN_TICK_BYTES = 7  # u16 x 3 + u8 n


def _decompress(payload: bytes, codec: int, source: str, stream_len: int) -> bytes:
    """Inflate at most stream_len + 1 bytes (a decompression bomb costs nothing); a stream
    that ends before its end-of-stream marker is refused as truncated."""
    if codec == CODEC_RAW:
        return payload
    if codec not in (CODEC_ZLIB, CODEC_LZMA):
        raise KitError("unknown codec (0 raw, 1 zlib, 2 lzma)", file=source, field="codec", value=codec)
    try:
        if codec == CODEC_ZLIB:
            dec = zlib.decompressobj()
            out = dec.decompress(payload, stream_len + 1)
            if len(out) <= stream_len and not dec.eof:
                out += dec.decompress(dec.unconsumed_tail, 1)  # let it read the trailer
        else:
            dec = lzma.LZMADecompressor()
            out = dec.decompress(payload, max_length=stream_len + 1)
            if len(out) <= stream_len and not dec.eof:
                out += dec.decompress(b"", max_length=1)  # let it read the index and footer
    except (zlib.error, lzma.LZMAError, EOFError) as exc:
        raise KitError(f"corrupt compressed stream ({exc})", file=source, field="stream") from exc
    if len(out) <= stream_len and not dec.eof:
        raise KitError("compressed stream truncated (no end-of-stream marker)", file=source, field="stream")
    return out


def pack_file(magic: bytes, n_ticks: int, raw: bytes, meta: dict, codec: int) -> bytes:
    meta_b = json.dumps(meta, sort_keys=True, separators=(",", ":")).encode("utf-8")
    return HEADER.pack(magic, VERSION, codec, 0, 0, n_ticks, len(raw), len(meta_b)) + meta_b + _compress(raw, codec)


def unpack_file(data: bytes, magic: bytes, source: str) -> tuple[int, bytes, dict]:
    """(n_ticks, raw stream, meta) of a stimulus or vector file; KitError naming the header field."""
    if len(data) < HEADER.size:
        raise KitError(f"file shorter than the {HEADER.size}-byte header", file=source, field="magic", value=len(data))
    mg, version, codec, reserved, reserved2, n_ticks, stream_len, meta_len = HEADER.unpack_from(data)
    if mg != magic:
        raise KitError(f"bad magic (expected {magic!r})", file=source, field="magic", value=mg)
    if version != VERSION:
        raise KitError(f"unsupported format version (this reader knows {VERSION})", file=source, field="version",
                       value=version)
    if reserved != 0 or reserved2 != 0:
        raise KitError("reserved byte must be 0", file=source, field="reserved", value=(reserved, reserved2))
    if HEADER.size + meta_len > len(data):
        raise KitError("metadata runs past the end of the file", file=source, field="meta_len", value=meta_len)
    try:
        meta_text = data[HEADER.size:HEADER.size + meta_len].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise KitError(f"metadata is not JSON ({exc})", file=source, field="meta") from exc
    meta = parse_json_text(meta_text, source, "metadata ", field="meta") if meta_len else {}
    if not isinstance(meta, dict):  # FORMAT.md: a JSON object; every user calls meta.get(...)
        raise KitError("metadata must be a JSON object", file=source, field="meta", value=short_value(meta))
    if stream_len > MAX_STREAM_BYTES:
        raise KitError(f"stream length above the {MAX_STREAM_BYTES}-byte limit", file=source, field="stream_len",
                       value=stream_len)
    raw = _decompress(data[HEADER.size + meta_len:], codec, source, stream_len)
    if len(raw) != stream_len:
        raise KitError(f"stream is {len(raw)} bytes, header says {stream_len} (truncated?)", file=source,
                       field="stream_len", value=stream_len)
    return n_ticks, raw, meta


def encode_stimulus(stim: Stimulus, codec: int = CODEC_LZMA) -> bytes:
    return pack_file(MAGIC, stim.n_ticks, tick_stream_bytes(stim), stim.meta, codec)


def write_stimulus(path: str | Path, stim: Stimulus, codec: int = CODEC_LZMA) -> Path:
    from ref.atomic import write_bytes

    write_bytes(path, encode_stimulus(stim, codec))
    return Path(path)


def read_file_bytes(path: str | Path) -> bytes:
    """A file's bytes; KitError (naming the file) when it cannot be read."""
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise KitError(f"cannot read ({exc.strerror})", file=path) from exc


def read_stimulus(path: str | Path) -> Stimulus:
    path = Path(path)
    n_ticks, raw, meta = unpack_file(read_file_bytes(path), MAGIC, str(path))
    stim = parse_tick_stream(raw, n_ticks, str(path))
    stim.meta = meta
    return stim


def raw_file_bytes(path: str | Path) -> bytes:
    """The same stimulus re-packed as codec 0, the form the C harness reads."""
    path = Path(path)
    n_ticks, raw, meta = unpack_file(read_file_bytes(path), MAGIC, str(path))
    return pack_file(MAGIC, n_ticks, raw, meta, CODEC_RAW)


class StimulusBuilder:
    """Appends ticks; host frames queued with ``send`` go out before the next tick."""

    def __init__(self, meta: dict | None = None) -> None:
        self._adc: list[tuple[int, int, int]] = []
        self._host = bytearray()
        self._offsets = [0]
        self._pending = bytearray()
        self.meta = dict(meta or {})

    def send(self, data: bytes) -> None:
        self._pending += data

    def tick(self, adc_fluid: int, adc_air: int, adc_defl: int) -> None:
        chunk = bytes(self._pending[:255])
        del self._pending[:255]
        self._adc.append((int(adc_fluid), int(adc_air), int(adc_defl)))
        self._host += chunk
        self._offsets.append(len(self._host))

    def ticks(self, adc: np.ndarray) -> None:
        """Many ticks at once (pending host bytes go out before the first ones, 255 per tick)."""
        adc = np.asarray(adc, dtype=np.int64).reshape(-1, 3)
        k = 0
        while self._pending and k < len(adc):
            self.tick(*adc[k])
            k += 1
        rest = adc[k:]
        self._adc.extend(map(tuple, rest.tolist()))
        self._offsets.extend([len(self._host)] * len(rest))

    @property
    def n_ticks(self) -> int:
        return len(self._adc)

    def build(self) -> Stimulus:
        if self._pending:
            raise KitError("host bytes queued after the last tick", field="host", value=len(self._pending))
        stim = Stimulus(adc=np.asarray(self._adc, dtype=np.int64).reshape(-1, 3).astype(np.uint16)
                        if self._adc else np.zeros((0, 3), np.uint16),
                        host_offsets=np.asarray(self._offsets, dtype=np.int64), host=bytes(self._host),
                        meta=self.meta)
        # Out-of-range codes are refused here, not silently wrapped by the uint16 cast.
        raw = np.asarray(self._adc, dtype=np.int64)
        if raw.size and (raw.min() < 0 or raw.max() > ADC_MAX):
            bad = np.argwhere((raw < 0) | (raw > ADC_MAX))[0]
            raise KitError(f"ADC code outside 0..{ADC_MAX}", row=int(bad[0]), field=CHANNELS[bad[1]],
                           value=int(raw[bad[0], bad[1]]))
        validate(stim)
        return stim
