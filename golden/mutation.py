"""Mutation check: plant typical firmware bugs one at a time and see which of the kit's checks catch each.

Each mutant is one textual edit of one C source (a missing ``int32_t`` cast, ``/``
for ``>>``, an off-by-one clamp, a flipped sign, a dropped rounding term, a wrong
table index, a protocol slip), applied to a temporary copy of the checkout's
``golden/firmware`` and ``golden/harness``. Checks, each independent:

- ``golden_check``: the mutant's host harness re-run on the committed stimuli
  against the committed vectors (what ``compliance golden check`` does);
- ``model_verify``: the mutant's vectors, as if recaptured, against the numba model
  (``compliance golden verify``: catches a bug that a recapture would bake in);
- ``model_differential``: the mutant as a shared library against the model on
  random streams (``verify.model_streams``, the differential test's generator);
- ``model_exhaustive``: the stateless sweeps (every code pair x integrator values);
- ``cross_target``: the same mutated source on the 8-bit AVR (simavr) against the
  host build of it (``golden.cross.run_on_target(..., src_dir=...)``), on the edge
  stimuli (the check that sees 16-bit ``int`` promotion bugs).

A mutant known to be equivalent (no input can tell it apart) says why. Run:
``python -m golden.mutation [--quick] [--only ID ...] [--json OUT]``; the report
section reads the cached JSON (``golden/build/mutation_report.json``).

Never: edits the checkout's sources (only the temporary copy), or commits a result.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REPORT_PATH = ROOT / "golden" / "build" / "mutation_report.json"
NON_STRICT = ("-Wno-error",)  # a mutant may warn; the checks, not the compiler, are under test
CHECKS = ("golden_check", "model_verify", "model_differential", "model_exhaustive", "cross_target")


@dataclass(frozen=True)
class Mutant:
    id: str
    file: str  # relative to golden/
    old: str
    new: str
    kind: str
    note: str = ""
    equivalent: str = ""  # why no input can tell it apart (empty: not equivalent)


MUTANTS: tuple[Mutant, ...] = (
    Mutant("cast_p_term", "firmware/src/ck_core.c", "(int32_t)s->e_q9_6 * CK_KP_Q8_7", "s->e_q9_6 * CK_KP_Q8_7",
           "missing int32_t cast", "int16 x int16 product: 16-bit on an 8-bit target, 32-bit on the host"),
    Mutant("cast_inc", "firmware/src/ck_core.c", "(int32_t)s->e_q9_6 * CK_KI_Q0_15", "s->e_q9_6 * CK_KI_Q0_15",
           "missing int32_t cast", "the integrator increment's product"),
    Mutant("div_for_shift_inc", "firmware/src/ck_core.c",
           "+ CK_HALF(CK_KI_SHIFT)) >> CK_KI_SHIFT;", "+ CK_HALF(CK_KI_SHIFT)) / (1 << CK_KI_SHIFT);",
           "/ for >>", "truncates negative increments towards zero"),
    Mutant("div_for_shift_code", "firmware/src/ck_core.c",
           "code = (u_q13 + CK_HALF(CK_U_FRAC_BITS)) >> CK_U_FRAC_BITS;",
           "code = (u_q13 + CK_HALF(CK_U_FRAC_BITS)) / ((int32_t)1 << CK_U_FRAC_BITS);",
           "/ for >>", "only differs below 0 (the low saturation flag)"),
    Mutant("clamp_dac_off_by_one", "firmware/src/ck_core.c", "if (code > CK_DAC_MAX) {", "if (code >= CK_DAC_MAX) {",
           "off-by-one clamp", "code 4095 flagged as saturated"),
    Mutant("clamp_integ_off_by_one", "firmware/src/ck_core.c", "} else if (cand_q12_19 > CK_INTEG_MAX_Q12_19) {",
           "} else if (cand_q12_19 >= CK_INTEG_MAX_Q12_19) {", "off-by-one clamp",
           "only the INTEG_LIMIT flag when the candidate equals the limit"),
    Mutant("sign_error", "firmware/src/ck_core.c", "(int16_t)(v_set - (int32_t)s->v_q9_6)",
           "(int16_t)((int32_t)s->v_q9_6 - v_set)", "flipped sign", "e = v - v_set"),
    Mutant("sign_antiwindup", "firmware/src/ck_core.c", "(u_cand_q13 > CK_U_MAX_Q13 && inc_q12_19 > 0)",
           "(u_cand_q13 > CK_U_MAX_Q13 && inc_q12_19 < 0)", "flipped sign", "anti-windup holds the wrong direction"),
    Mutant("drop_round_inc", "firmware/src/ck_core.c", "* CK_KI_Q0_15 + CK_HALF(CK_KI_SHIFT)) >> CK_KI_SHIFT",
           "* CK_KI_Q0_15) >> CK_KI_SHIFT", "dropped rounding term", "increment floors instead of rounding"),
    Mutant("drop_round_interp", "firmware/src/ck_core.c", "(d * (int32_t)frac + CK_HALF(shift)) >> shift",
           "(d * (int32_t)frac) >> shift", "dropped rounding term", "table interpolation floors"),
    Mutant("drop_round_u", "firmware/src/ck_core.c",
           "((s->integ_q12_19 + CK_HALF(CK_INTEG_TO_U_SHIFT)) >> CK_INTEG_TO_U_SHIFT)",
           "(s->integ_q12_19 >> CK_INTEG_TO_U_SHIFT)", "dropped rounding term", "integrator to output floors"),
    Mutant("index_vol", "firmware/src/ck_core.c", "CK_READ_TABLE(ck_vol_table, j + 1u)", "CK_READ_TABLE(ck_vol_table, j)",
           "wrong table index", "volume never interpolates"),
    Mutant("index_sp", "firmware/src/ck_setpoint.c", "ck_interp(t[j], t[j + 1u], f", "ck_interp(t[j], t[j], f",
           "wrong table index", "set point never interpolates"),
    Mutant("vent_strict", "firmware/src/ck_core.c", "} else if (s->p_air_q9_6 >= CK_P_AIR_LIMIT_Q9_6 ||",
           "} else if (s->p_air_q9_6 > CK_P_AIR_LIMIT_Q9_6 ||", "off-by-one comparison",
           "does not vent exactly at the limit",
           equivalent="no ADC code converts to exactly CK_P_AIR_LIMIT_Q9_6 (codes 921/922 give 16547/16567 "
                      "vs 16549), so > and >= agree on every input; the over-pressure FLAG test still uses >="),
    Mutant("stuck_off_by_one", "firmware/src/ck_core.c", "return (uint8_t)(*ticks >= (uint8_t)CK_STUCK_TICKS);",
           "return (uint8_t)(*ticks > (uint8_t)CK_STUCK_TICKS);", "off-by-one comparison",
           "a frozen sensor is never reported (the counter saturates at CK_STUCK_TICKS)"),
    Mutant("range_edge", "firmware/src/ck_core.c", "if (adc_fluid < (uint16_t)CK_P_CODE_MIN ||",
           "if (adc_fluid <= (uint16_t)CK_P_CODE_MIN ||", "off-by-one range check",
           "the lowest plausible fluid code is called a fault"),
    Mutant("air_fault_no_vent", "firmware/src/ck_core.c",
           "CK_P_AIR_LIMIT_Q9_6 || (fault & (uint8_t)CK_FAULT_AIR)) {",
           "CK_P_AIR_LIMIT_Q9_6) {", "missing safety branch",
           "a blind over-pressure watch holds the closed centre instead of venting"),
    Mutant("enable_range", "firmware/src/ck_protocol.c", "if (p[0] > 1u) {", "if (p[0] > 2u) {",
           "off-by-one range check", "SET_ENABLE 2 accepted"),
    Mutant("timeout_off_by_one", "firmware/src/ck_protocol.c", "if (rx->age_ticks >= (uint8_t)CK_RX_TIMEOUT_TICKS) {",
           "if (rx->age_ticks > (uint8_t)CK_RX_TIMEOUT_TICKS) {", "off-by-one comparison",
           "partial frames live one tick longer"),
    Mutant("fill_rate", "firmware/src/ck_setpoint.c", "for (k = 0; k < (uint8_t)CK_SP_FILL_PER_TICK",
           "for (k = 0; k <= (uint8_t)CK_SP_FILL_PER_TICK", "off-by-one loop bound",
           "one entry more per tick: the curve swaps in earlier"),
    Mutant("cast_frac_equivalent", "firmware/src/ck_core.c", "(d * (int32_t)frac + CK_HALF(shift))",
           "(d * frac + CK_HALF(shift))", "missing cast (equivalent)", "",
           equivalent="d is int32_t, so frac (uint16_t) converts to int32_t on every target anyway"),
)


@dataclass
class MutantResult:
    id: str
    kind: str
    note: str
    equivalent: str
    built: bool
    caught: dict = field(default_factory=dict)  # check -> True/False/None (None: not run)
    detail: dict = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def any_caught(self) -> bool:
        return any(v for v in self.caught.values())


def _make_tree(tmp: Path, m: Mutant) -> Path:
    """A checkout-shaped copy (tmp/golden/{firmware,harness}) with the mutant applied."""
    g = tmp / "golden"
    shutil.copytree(ROOT / "golden" / "firmware", g / "firmware")
    shutil.copytree(ROOT / "golden" / "harness", g / "harness")
    path = g / m.file
    text = path.read_text()
    if text.count(m.old) != 1:
        raise RuntimeError(f"mutant {m.id}: pattern found {text.count(m.old)} times in {m.file} (firmware changed?)")
    path.write_text(text.replace(m.old, m.new))
    return tmp


def _pairs(quick: bool):
    from verify.model_check import find_pairs

    pairs = find_pairs(ROOT / "golden" / "vectors")
    if quick:
        pairs = [p for p in pairs if p.name.startswith("edge_")] + [p for p in pairs if p.name == "random_frames"]
    return pairs


def _golden_and_model(root: Path, quick: bool) -> tuple[bool, bool, str, str]:
    from golden.build import build_harness, run_harness_raw
    from golden.stimulus import read_stimulus
    from golden.vectors import read_raw_records
    from verify.model_runtime import run_model_raw

    exe = build_harness(extra_flags=NON_STRICT, root=root)
    g_caught = m_caught = False
    g_where = m_where = ""
    for p in _pairs(quick):
        _, raw = run_harness_raw(p.stimulus, exe)
        _, committed = read_raw_records(p.vectors)
        if raw != committed and not g_caught:
            g_caught, g_where = True, p.name
        if raw != run_model_raw(read_stimulus(p.stimulus)) and not m_caught:
            m_caught, m_where = True, p.name
        if g_caught and m_caught:
            break
    return g_caught, m_caught, g_where, m_where


def _differential(root: Path, quick: bool) -> tuple[bool, str]:
    from golden.stimulus import tick_stream_bytes
    from ref.int_model import encode_records
    from verify.c_ffi import CFirmware
    from verify.model_runtime import new_model
    from verify.model_streams import TRAFFIC_KINDS, Segment, StreamSpec, build_stream

    fw = CFirmware(root=root, extra_flags=NON_STRICT)
    n_specs = 4 if quick else 12
    for seed in range(n_specs):
        kinds = ("sine", "walk", "noise", "rail", "step", "overpressure")
        segs = tuple(Segment(kinds[(seed + i) % len(kinds)], 5000, a=seed) for i in range(4))
        spec = StreamSpec(seed=1000 + seed, segments=segs, frame_rate=(0.002, 0.02, 0.1)[seed % 3],
                          traffic=TRAFFIC_KINDS)
        stim = build_stream(spec)
        raw_c = fw.run(fw.new_state(), tick_stream_bytes(stim), stim.n_ticks)
        r = new_model().run(stim.adc.astype(np.int64), np.frombuffer(stim.host, np.uint8), stim.host_offsets)
        if raw_c != encode_records(r.out, r.reply_bytes, r.reply_offsets):
            return True, f"seed {spec.seed}"
    return False, ""


def _exhaustive(root: Path) -> tuple[bool, str]:
    from golden import protocol as P
    from golden.stimuli import overpressure_code
    from ref.datapath_constants import build_constants
    from verify.c_ffi import CFirmware
    from verify.model_runtime import model_sweep, new_model

    c = build_constants().as_dict()
    fw = CFirmware(root=root, extra_flags=NON_STRICT)
    s, m = fw.new_state(), new_model()
    fw.send(s, P.encode_set_enable(1))
    m.rx(P.encode_set_enable(1))
    fw.pop_replies(s)
    m.pop_replies()
    codes = np.arange(1024)
    f, d = np.meshgrid(codes, codes, indexing="ij")
    imax = c["CK_INTEG_MAX_Q12_19"]
    for air in (100, overpressure_code()):
        adc = np.stack([f.ravel(), np.full(f.size, air), d.ravel()], axis=1)
        for iv in (0, imax, -imax, 32, -33):
            integ = np.full(len(adc), iv, np.int64)
            if not np.array_equal(fw.sweep(s, adc, integ), model_sweep(m.st, m.k, adc, integ)):
                return True, f"air {air}, integ {iv}"
    return False, ""


def _cross(root: Path) -> tuple[bool | None, str]:
    import shutil as sh

    if sh.which("avr-gcc") is None or sh.which("simavr") is None:
        return None, "avr-gcc/simavr not installed"
    from golden.cross import run_on_target

    for p in _pairs(True):
        if not p.name.startswith("edge_"):
            continue
        host = run_on_target("host", p.stimulus, src_dir=root / "golden")
        avr = run_on_target("avr", p.stimulus, src_dir=root / "golden")
        if host != avr:
            return True, p.name
    return False, ""


def run_mutant(m: Mutant, quick: bool = False, checks: tuple[str, ...] = CHECKS) -> MutantResult:
    t0 = time.perf_counter()
    res = MutantResult(m.id, m.kind, m.note, m.equivalent, built=True, caught={c: None for c in CHECKS})
    with tempfile.TemporaryDirectory(prefix=f"ck-mutant-{m.id}-") as td:
        root = _make_tree(Path(td), m)
        try:
            if "golden_check" in checks or "model_verify" in checks:
                g, mv, gw, mw = _golden_and_model(root, quick)
                res.caught["golden_check"], res.caught["model_verify"] = g, mv
                res.detail["golden_check"], res.detail["model_verify"] = gw, mw
            if "model_differential" in checks:
                res.caught["model_differential"], res.detail["model_differential"] = _differential(root, quick)
            if "model_exhaustive" in checks:
                res.caught["model_exhaustive"], res.detail["model_exhaustive"] = _exhaustive(root)
            if "cross_target" in checks:
                res.caught["cross_target"], res.detail["cross_target"] = _cross(root)
        except RuntimeError as exc:  # the compiler refused the mutant: caught at build time
            res.built = False
            res.detail["build"] = str(exc).splitlines()[0][:200]
    res.seconds = round(time.perf_counter() - t0, 2)
    return res


def summarize(results: list[MutantResult]) -> dict:
    non_eq = [r for r in results if not r.equivalent]
    caught = [r for r in non_eq if r.any_caught or not r.built]
    per_check = {c: sum(1 for r in non_eq if r.caught.get(c)) for c in CHECKS}
    return {"mutants": len(results), "non_equivalent": len(non_eq), "caught": len(caught),
            "share_caught": round(len(caught) / len(non_eq), 4) if non_eq else 1.0,
            "caught_per_check": per_check,
            "equivalent_not_caught": [r.id for r in results if r.equivalent and not r.any_caught],
            "equivalent_but_caught": [r.id for r in results if r.equivalent and r.any_caught]}


def run_all(quick: bool = False, only: list[str] | None = None, checks: tuple[str, ...] = CHECKS,
            log=sys.stderr) -> dict:
    chosen = [m for m in MUTANTS if not only or m.id in only]
    results = []
    for m in chosen:
        r = run_mutant(m, quick, checks)
        results.append(r)
        flag = "caught" if (r.any_caught or not r.built) else ("equivalent" if r.equivalent else "MISSED")
        print(f"{m.id:24s} {flag:10s} " + " ".join(f"{c}={r.caught[c]}" for c in CHECKS) + f" ({r.seconds} s)",
              file=log)
    return {"run_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()), "quick": quick, "checks": list(checks),
            "summary": summarize(results), "results": [asdict(r) for r in results]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m golden.mutation", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="edge + random_frames stimuli, fewer random streams")
    ap.add_argument("--only", nargs="*", metavar="ID", help="only these mutants")
    ap.add_argument("--no-cross", action="store_true", help="skip the AVR cross-target check")
    ap.add_argument("--json", default=str(REPORT_PATH), metavar="OUT", help=f"result JSON (default {REPORT_PATH})")
    a = ap.parse_args(argv)
    checks = tuple(c for c in CHECKS if not (a.no_cross and c == "cross_target"))
    rep = run_all(a.quick, a.only, checks)
    from ref.atomic import write_json

    write_json(a.json, rep)
    s = rep["summary"]
    print(f"caught {s['caught']}/{s['non_equivalent']} non-equivalent mutants ({100 * s['share_caught']:.0f} %); "
          f"per check {s['caught_per_check']}; equivalent {s['equivalent_not_caught']} -> {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
