"""The FDA MCL diagnosis on excerpts: does an excerpt give its whole file's verdict, and what do files of the
database that are not bundled give?

``python -m verify.benchmarks.fda_excerpts OUT`` diagnoses, with the two-element Windkessel:
- each bundled file whole and its first ``fda.EXCERPT_S`` seconds (``LoopRecording.head``), and says whether
  the two name the same families in the same order (``agree``);
- each excerpt in data/fda-mcl-excerpts/: the first ``EXCERPT_S`` seconds of files the kit does not bundle. The
  store they were copied from serves a file 16 KB at a time, so only excerpts were copied (README there).
It writes one JSON object to OUT, atomically, checking OUT before the first diagnosis. The report's FDA
section reads the committed run (data/benchmarks/fda_excerpts.json) for the first part and diagnoses the
excerpts itself.

Never: tune anything on the excerpts. They were diagnosed once, on the engine as it stood (session 27).
"""

from __future__ import annotations

import sys
from pathlib import Path


def _record(rec) -> dict:
    from verify.diagnose.engine import diagnose
    from verify.diagnose.fda_verdict import verdict_row
    from verify.diagnose.nominal.windkessel import Windkessel2

    nominal = Windkessel2()
    diag = diagnose(rec, nominal)
    d = diag.to_json()
    named = {k: {"value": v["value"], "sigma": v["sigma"], "unit": v["unit"]}
             for k, v in d["parameters"]["final"].items() if k not in d["parameters"]["nominal_only"]}
    return {"effects": d["effects"], "aliases": d.get("aliases", {}), **verdict_row(d, nominal.outputs[0]),
            "named_parameters": named, "duration_s": rec.duration_s, "seconds": diag.timing_s}


def run(out: str | Path) -> dict:
    from ref.atomic import check_out_file, write_json
    from ref.errors import KitError
    from verify.diagnose.fda import (BUNDLED_FILES, EXCERPT_FILES, EXCERPT_S, bundled_fda_dir, excerpt_fda_dir,
                                     read_fda_csv)

    out = check_out_file(out, field="output")
    folder, ex_dir = bundled_fda_dir(), excerpt_fda_dir()
    if folder is None:
        raise KitError("the bundled FDA files were not found (COMPLIANCE_FDA_DIR, data/fda-mcl/)", field="bundled")
    missing = [f for f in EXCERPT_FILES if not (ex_dir / f).exists()]
    if missing:
        raise KitError("excerpt missing", file=ex_dir / missing[0], field="excerpt")
    bundled = []
    for f in BUNDLED_FILES:
        whole = read_fda_csv(folder / f)
        w, e = _record(whole), _record(whole.head(EXCERPT_S))
        bundled.append({"file": f, "whole": w, "excerpt": e, "agree": w["effects"] == e["effects"]})
    excerpts = [{"file": f, "database_path": src, **_record(read_fda_csv(ex_dir / f))}
                for f, src in EXCERPT_FILES.items()]
    res = {"excerpt_s": EXCERPT_S, "bundled": bundled, "excerpts": excerpts,
           "agree": sum(r["agree"] for r in bundled)}
    write_json(out, res)
    return res


def main(argv: list[str] | None = None) -> int:
    import argparse

    from ref.errors import KitError

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="the JSON file to write (data/benchmarks/fda_excerpts.json is the committed run)")
    a = ap.parse_args(argv)
    try:
        res = run(a.out)
    except (KitError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for r in res["bundled"]:
        print(f"{r['file']}: whole {r['whole']['in order']} | first {res['excerpt_s']:g} s {r['excerpt']['in order']}"
              f" | {'agree' if r['agree'] else 'DIFFER'}")
    for r in res["excerpts"]:
        print(f"{r['file']}: {r['in order']} (held-out rms {r['held-out change']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
