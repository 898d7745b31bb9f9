"""Renders the firmware's generated C sources from the Python constants.

``ref.datapath_constants.build_constants()`` (every datapath integer, with
its real value and rounding error) and ``golden.protocol`` (frame codes) become
``golden/firmware/include/ck_params.h`` and ``golden/firmware/src/ck_tables.c``
(the volume table, placed in flash through ``CK_FLASH``). ``--check`` exits 1
naming the stale file; ``tests/test_golden_header.py`` runs it.

Never: rounds a constant (that is ``ref.datapath_constants``'s job), or writes
a file other than the two above (``write`` is atomic).

    python -m golden.header           # rewrite both files
    python -m golden.header --check   # exit 1 when either differs from a fresh render
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "golden" / "firmware"
PARAMS_H = FIRMWARE / "include" / "ck_params.h"
TABLES_C = FIRMWARE / "src" / "ck_tables.c"
# The generator's own sources: their hash is printed in the generated files.
GENERATOR_SOURCES = (ROOT / "golden" / "header.py", ROOT / "ref" / "datapath_constants.py")

_C_LITERAL = {"int16_t": "{v}", "uint16_t": "{v}u", "int32_t": "INT32_C({v})", "uint8_t": "{v}u"}


def generator_hash() -> str:
    h = hashlib.sha256()
    for p in GENERATOR_SOURCES:
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def _banner(what: str) -> str:
    return (f"/* {what}\n"
            " * GENERATED — do not edit. Source: ref/datapath_constants.py and golden/protocol.py,\n"
            " * rendered by golden/header.py (python -m golden.header).\n"
            f" * generator sha256: {generator_hash()}\n */\n")


def _fmt_err(x: float) -> str:
    return f"{x:+.3e}"


def _check_overflow_arguments(c) -> None:
    """The overflow arguments of FORMATS.md, re-checked on the actual integers (ValueError on a breach)."""
    d = c.as_dict()
    vol = [int(v) for v in c.vol_table_q9_6]
    lim16 = (-(1 << 15), (1 << 15) - 1)
    lim32 = (-(1 << 31), (1 << 31) - 1)
    p_hi = (1 << d["CK_ADC_BITS"]) * d["CK_P_GAIN"] + d["CK_P_OFFSET"]  # code 1024: the last table entry
    checks = {
        "pressure product at code 1024 fits int32": lim32[0] <= p_hi <= lim32[1],
        "pressure at code 1024 fits int16": (p_hi >> 16) <= lim16[1],
        "e = v_set - v fits int16": d["CK_V_SET_MAX_Q9_6"] - min(vol) <= lim16[1]
        and d["CK_V_SET_MIN_Q9_6"] - max(vol) >= lim16[0],
        "slope * p fits int32": d["CK_SLOPE_MAX_Q4_12"] * max(abs(p_hi >> 16), abs(d["CK_P_OFFSET"] >> 16)) < lim32[1],
        "integrator + increment fits int32": d["CK_INTEG_MAX_Q12_19"] + 32768 * abs(d["CK_KI_Q0_15"]) // 4 < lim32[1],
        "output sum fits int32": d["CK_CENTRE_Q13"] + 32768 * abs(d["CK_KP_Q8_7"])
        + (d["CK_INTEG_MAX_Q12_19"] >> 6) + 8192 < lim32[1],
        "volume table non-decreasing": all(b >= a for a, b in zip(vol, vol[1:])),
        "stuck counter fits uint8": 1 <= d["CK_STUCK_TICKS"] <= 255,
        "fault code limits inside the ADC range": 0 < d["CK_P_CODE_MIN"] < d["CK_P_CODE_MAX"] < d["CK_ADC_MAX"]
        and 0 < d["CK_DEFL_CODE_MIN"] < d["CK_DEFL_CODE_MAX"] < d["CK_ADC_MAX"],
        "set-point travel fits int16": 0 < d["CK_STUCK_DV_Q9_6"] <= d["CK_V_SET_MAX_Q9_6"] - d["CK_V_SET_MIN_Q9_6"],
    }
    bad = [k for k, ok in checks.items() if not ok]
    if bad:
        raise ValueError("datapath overflow argument fails: " + "; ".join(bad))


def render_params_h() -> str:
    from ref.datapath_constants import build_constants
    from golden.protocol import C_IDENTIFIERS

    c = build_constants()
    _check_overflow_arguments(c)
    out = [_banner("ck_params.h: every datapath constant and protocol identifier of the firmware."),
           "#ifndef CK_PARAMS_H", "#define CK_PARAMS_H", "", "#include <stdint.h>", '#include "ck_port.h"', "",
           "/* Datapath constants. Beside each: the real value it stands for, the value the",
           " * integer represents (value / 2^frac_bits), and the rounding error (abs, rel). */", ""]
    for k in c.scalars:
        lit = _C_LITERAL[k.c_type].format(v=k.value)
        out.append(f"/* {k.note}. {k.c_type}, {k.unit}, 2^-{k.frac_bits} scale:" if k.frac_bits
                   else f"/* {k.note}. {k.c_type}, {k.unit}, exact integer:")
        if k.frac_bits:
            out.append(f" *   real {k.real!r}, represented {k.represented!r},"
                       f" error {_fmt_err(k.abs_error)} abs, {_fmt_err(k.rel_error)} rel */")
        else:
            out.append(f" *   real {k.real!r}, represented {k.represented!r}, error 0 */")
        out.append(f"#define {k.name} ({lit})")
    out += ["", "/* Volume table: deflection code j << CK_VOL_TABLE_SHIFT -> volume, Q9.6 mL (ck_tables.c). */",
            "extern const int16_t CK_FLASH ck_vol_table[CK_VOL_TABLE_LEN];",
            f"#define CK_VOL_TABLE_MIN_Q9_6 ({int(c.vol_table_q9_6.min())})",
            f"#define CK_VOL_TABLE_MAX_Q9_6 ({int(c.vol_table_q9_6.max())})", "",
            "/* CRC-8 (poly 0x07) of each byte value, for the reply and frame checks (ck_tables.c). */",
            "extern const uint8_t CK_FLASH ck_crc8_table[256];", "",
            "/* Host protocol identifiers (golden/protocol.py; PROTOCOL.md). */"]
    for name, value, note in C_IDENTIFIERS:
        out.append(f"#define {name} ({value}u) /* {note} */" if value > 127 else f"#define {name} ({value}) /* {note} */")
    out += ["", "#endif /* CK_PARAMS_H */", ""]
    return "\n".join(out)


def render_tables_c() -> str:
    from ref.datapath_constants import build_constants, deflection_code_to_w_mm

    c = build_constants()
    fmt = c.fmt
    codes = [j << fmt.vol_table_shift for j in range(fmt.vol_table_len)]
    w_mm = deflection_code_to_w_mm(codes, fmt)
    lsb = 1.0 / (1 << fmt.v_frac_bits)
    out = [_banner("ck_tables.c: the volume table (membrane model, ref.membrane.volume_coordinate_mL) and the CRC-8 table."),
           '#include "ck_params.h"', "",
           "/* entry j: deflection code j << CK_VOL_TABLE_SHIFT (bin middle, w mm); Q9.6 mL;",
           " * beside each: real mL from the membrane model, represented mL, rounding error mL. */",
           "const int16_t CK_FLASH ck_vol_table[CK_VOL_TABLE_LEN] = {"]
    for j, (q, real) in enumerate(zip(c.vol_table_q9_6, c.vol_table_real_mL)):
        rep = int(q) * lsb
        sep = "," if j + 1 < fmt.vol_table_len else ""
        out.append(f"    {int(q):6d}{sep} /* [{j:2d}] code {codes[j]:4d}, w {w_mm[j]:+8.3f} mm: real {real:9.4f} mL,"
                   f" represented {rep:9.4f} mL, error {rep - real:+.4f} mL */")
    out += ["};", "", "/* CRC-8/SMBUS (poly 0x07, MSB first) of each byte value: crc = table[crc ^ byte]. */",
            "const uint8_t CK_FLASH ck_crc8_table[256] = {"]
    from golden.protocol import crc8

    vals = [crc8([b]) for b in range(256)]
    for k in range(0, 256, 16):
        sep = "," if k + 16 < 256 else ""
        out.append("    " + ", ".join(f"0x{v:02x}u" for v in vals[k:k + 16]) + sep)
    out += ["};", ""]
    return "\n".join(out)


TARGETS = ((PARAMS_H, render_params_h), (TABLES_C, render_tables_c))


def stale_files() -> list[Path]:
    return [p for p, render in TARGETS if not p.exists() or p.read_text(encoding="utf-8") != render()]


def write() -> list[Path]:
    from ref.atomic import write_text

    written = []
    for p, render in TARGETS:
        text = render()
        if not p.exists() or p.read_text(encoding="utf-8") != text:
            write_text(p, text)
            written.append(p)
    return written


def _rel(p: Path) -> Path:
    return p.relative_to(ROOT) if p.is_relative_to(ROOT) else p


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m golden.header", description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 when a generated file is stale")
    args = ap.parse_args(argv)
    if args.check:
        stale = stale_files()
        for p in stale:
            print(f"{_rel(p)}: stale (regenerate with: python -m golden.header)", file=sys.stderr)
        return 1 if stale else 0
    for p in write():
        print(f"wrote {_rel(p)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
