"""`compliance diagnose REC --out DIR [--nominal NAME]`: why simulation and recording disagree.

Writes DIR/diagnosis.json and DIR/index.html (built in a staging folder and
swapped in). The nominal model is chosen from the file's layout unless given:
the FDA mock-loop layout -> `windkessel2`, a bench recording -> `chamber`. Never: do the diagnosis here.
"""

from __future__ import annotations

import argparse

ORDER = 60


def _nominal_names() -> list[str]:
    from verify.diagnose.base import nominal_classes

    return sorted(nominal_classes())


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("diagnose", help="locate the model/recording mismatch, name and model the left-out physics")
    p.add_argument("recording", metavar="REC", help="recording file: a bench recording (recording-format.md) or the FDA mock-loop CSV layout")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder for diagnosis.json and index.html")
    p.add_argument("--nominal", default=None, choices=_nominal_names(),
                   help="nominal model (default: chosen from the file's layout)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ref.atomic import check_out_dir
    from ref.errors import KitError
    from verify.diagnose.base import nominal_classes
    from verify.diagnose.engine import diagnose
    from verify.diagnose.fda import read_fda_csv, sniff_layout

    rec_path = Path(args.recording)
    if not rec_path.exists():
        raise KitError("no such file", file=rec_path)
    check_out_dir(args.out)  # before the diagnosis, not after it
    layout = sniff_layout(rec_path)
    available = nominal_classes()
    if layout == "bench":
        from ref.recording import read_recording

        name = args.nominal or "chamber"
        if name != "chamber":
            raise KitError(f"a bench recording (recording-format.md) is diagnosed against the chamber nominal "
                           f"model, not {name}", file=rec_path, field="--nominal", value=name)
        diag = diagnose(read_recording(rec_path), available[name]())
        return _write(args, rec_path, diag)
    if layout != "fda":
        raise KitError("not a recognised layout: expected the FDA mock-loop CSV (4 numeric columns: time s, "
                       "central flow mL/s, central pressure mmHg, peripheral pressure mmHg)", file=rec_path)
    name = args.nominal or "windkessel2"
    if name == "chamber":
        raise KitError("the chamber nominal model needs a bench recording (recording-format.md: .csv with its "
                       ".json sidecar, .parquet or .tdms)", file=rec_path, field="--nominal", value=name)
    nominal = available[name]()
    recording = read_fda_csv(rec_path)
    diag = diagnose(recording, nominal)
    return _write(args, rec_path, diag)


def _write(args: argparse.Namespace, rec_path, diag) -> int:
    from pathlib import Path

    from ref.atomic import atomic_dir, write_json, write_text
    from verify.diagnose.report_page import page

    with atomic_dir(args.out) as staging:
        write_json(staging / "diagnosis.json", diag.to_json())
        write_text(staging / "index.html", page(diag))
    imp = diag.fit["heldout_rms_change_pct"]
    print(f"{rec_path.name}: effect {diag.effect}; named {diag.effects or ['none']}; held-out rms change "
          + ", ".join(f"{c} {v:+.1f} %" for c, v in imp.items()) + f"; written {Path(args.out) / 'diagnosis.json'}")
    return 0
