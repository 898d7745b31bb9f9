"""Vector files: what the firmware did, tick by tick (golden/vectors/FORMAT.md).

Per tick, little-endian: ``u16 dac, i32 integ_q12_19, i16 v_q9_6, i16
v_set_q9_6, i16 e_q9_6, u8 flags, i16 p_fluid_q9_6, i16 p_air_q9_6, u8 n, n
reply bytes`` (the record ``ck_record_encode`` writes), behind the same
24-byte header as a stimulus with magic ``CKVECT``.

Never: produces vectors itself (they come from the firmware only, through
``golden.build.run_harness``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ref.errors import KitError
from ref.user_values import short_value
from golden.stimulus import CODEC_LZMA, CODEC_RAW, pack_file, read_file_bytes, unpack_file

MAGIC = b"CKVECT"
RECORD_FIXED = 19
# (name, numpy dtype, byte offset) of the fixed part of a record.
FIELDS = (("dac", "<u2", 0), ("integ_q12_19", "<i4", 2), ("v_q9_6", "<i2", 6), ("v_set_q9_6", "<i2", 8),
          ("e_q9_6", "<i2", 10), ("flags", "<u2", 12), ("p_fluid_q9_6", "<i2", 14), ("p_air_q9_6", "<i2", 16))
_FIXED_DTYPE = np.dtype({"names": [f[0] for f in FIELDS] + ["n"],
                         "formats": [f[1] for f in FIELDS] + ["u1"],
                         "offsets": [f[2] for f in FIELDS] + [18], "itemsize": RECORD_FIXED})


@dataclass
class Vectors:
    """Columns of the fixed fields (numpy arrays, one per name in FIELDS) and the reply bytes per tick."""

    columns: dict[str, np.ndarray]
    reply_offsets: np.ndarray  # int64, n+1
    replies: bytes
    raw: bytes  # the record stream as written (for byte-exact comparison)
    meta: dict = field(default_factory=dict)

    @property
    def n_ticks(self) -> int:
        return int(len(self.reply_offsets) - 1)

    def reply_bytes(self, t: int) -> bytes:
        return self.replies[int(self.reply_offsets[t]):int(self.reply_offsets[t + 1])]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


def decode_records(raw: bytes, n_ticks: int | None = None, source: str = "vector records") -> Vectors:
    """Parse concatenated records (``n_ticks`` checked when given); KitError naming tick and field."""
    starts: list[int] = []
    pos, end = 0, len(raw)
    while pos < end:
        if end - pos < RECORD_FIXED:
            raise KitError("truncated record", file=source, row=len(starts), field="dac", value=end - pos)
        starts.append(pos)
        pos += RECORD_FIXED + raw[pos + RECORD_FIXED - 1]
    if pos != end:
        raise KitError("truncated reply bytes", file=source, row=len(starts) - 1, field="replies")
    if n_ticks is not None and len(starts) != n_ticks:
        raise KitError(f"{len(starts)} records, header says {n_ticks}", file=source, field="n_ticks", value=n_ticks)
    st = np.asarray(starts, dtype=np.int64)
    buf = np.frombuffer(raw, dtype=np.uint8)
    idx = st[:, None] + np.arange(RECORD_FIXED)[None, :]
    fixed = buf[idx].copy().view(_FIXED_DTYPE).reshape(-1) if len(st) else np.zeros(0, _FIXED_DTYPE)
    cols = {name: np.ascontiguousarray(fixed[name]).astype(fixed.dtype[name].newbyteorder("="))
            for name, _, _ in FIELDS}
    n = fixed["n"].astype(np.int64)
    offsets = np.zeros(len(st) + 1, dtype=np.int64)
    np.cumsum(n, out=offsets[1:])
    rep = bytearray()
    for t in np.flatnonzero(n):
        a = int(st[t]) + RECORD_FIXED
        rep += raw[a:a + int(n[t])]
    return Vectors(columns=cols, reply_offsets=offsets, replies=bytes(rep), raw=bytes(raw))


def encode_vectors(n_ticks: int, raw: bytes, meta: dict | None = None, codec: int = CODEC_LZMA) -> bytes:
    return pack_file(MAGIC, n_ticks, raw, meta or {}, codec)


def write_vectors(path: str | Path, n_ticks: int, raw: bytes, meta: dict | None = None,
                  codec: int = CODEC_LZMA) -> Path:
    from ref.atomic import write_bytes

    decode_records(raw, n_ticks, str(path))  # never write a file the reader would refuse
    write_bytes(path, encode_vectors(n_ticks, raw, meta, codec))
    return Path(path)


# Result metadata keys that `compliance golden diff` uses (verify.result_diff), and their JSON type.
RESULT_META_TYPES = {"stimulus": str, "stimulus_sha256": str}  # all JSON strings


def check_result_meta(meta: dict, source: str | Path) -> None:
    """KitError naming ``meta.KEY`` when a key that names the stimulus has the wrong type."""
    for key, typ in RESULT_META_TYPES.items():
        if key in meta and meta[key] is not None and not isinstance(meta[key], typ):
            raise KitError("must be a JSON string", file=source, field=f"meta.{key}",
                           value=short_value(meta[key]))


def read_vectors(path: str | Path) -> Vectors:
    path = Path(path)
    n_ticks, raw, meta = unpack_file(read_file_bytes(path), MAGIC, str(path))
    check_result_meta(meta, path)
    vec = decode_records(raw, n_ticks, str(path))
    vec.meta = meta
    return vec


def read_raw_records(path: str | Path) -> tuple[int, bytes]:
    """(n_ticks, record stream) without decoding the columns."""
    path = Path(path)
    n_ticks, raw, _ = unpack_file(read_file_bytes(path), MAGIC, str(path))
    return n_ticks, raw


__all__ = ["Vectors", "decode_records", "read_vectors", "write_vectors", "encode_vectors", "read_raw_records",
           "check_result_meta", "FIELDS", "RECORD_FIXED", "MAGIC", "CODEC_RAW", "CODEC_LZMA"]


FORMATS_MD = Path(__file__).resolve().parent / "firmware" / "FORMATS.md"


def read_ranges_table(path: str | Path = FORMATS_MD) -> dict[str, tuple[int, int]]:
    """The claimed integer ranges of golden/firmware/FORMATS.md (between the RANGES markers)."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    try:
        body = text.split("<!-- RANGES BEGIN -->", 1)[1].split("<!-- RANGES END -->", 1)[0]
    except IndexError as exc:
        raise KitError("no RANGES markers", file=path, field="RANGES") from exc
    out: dict[str, tuple[int, int]] = {}
    for line in body.strip().splitlines()[2:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        try:
            lo, hi = int(cells[3]), int(cells[4])
        except (IndexError, ValueError) as exc:
            raise KitError("claimed min/max must be integers", file=path, field=cells[0] if cells else "?") from exc
        for name in cells[0].split(","):
            out[name.strip()] = (lo, hi)
    return out


def observed_ranges(vecs: "list[Vectors]") -> dict[str, tuple[int, int]]:
    """Min and max over the given vector sets of every recorded field and of the PI's
    intermediate terms recomputed from the recorded error and integrator (docs/datapath.md)."""
    from ref.datapath_constants import build_constants

    c = build_constants().as_dict()
    lo: dict[str, int] = {}
    hi: dict[str, int] = {}
    for v in vecs:
        cols = {k: a.astype(np.int64) for k, a in v.columns.items() if k != "flags"}
        e, integ = cols["e_q9_6"], cols["integ_q12_19"]
        cols["p_term_q13"] = e * c["CK_KP_Q8_7"]
        cols["inc_q12_19"] = (e * c["CK_KI_Q0_15"] + (1 << (c["CK_KI_SHIFT"] - 1))) >> c["CK_KI_SHIFT"]
        cols["u_q13"] = c["CK_CENTRE_Q13"] + cols["p_term_q13"] + ((integ + 32) >> c["CK_INTEG_TO_U_SHIFT"])
        for k, a in cols.items():
            if len(a):
                lo[k] = min(lo.get(k, int(a.min())), int(a.min()))
                hi[k] = max(hi.get(k, int(a.max())), int(a.max()))
    return {k: (lo[k], hi[k]) for k in lo}
