"""`compliance report --out DIR`: the kit's main job."""

from __future__ import annotations

import argparse

ORDER = 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="write the HTML report on the bundled defaults")
    p.add_argument("--out", default="report", help="output folder (default: report/)")
    p.add_argument("--quick", action="store_true", help="shorter runs where a section offers them")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ref.atomic import check_out_dir
    from verify.report import build_report

    check_out_dir(args.out)  # before the sections run, not after them
    path = build_report(args.out, quick=args.quick)
    print(f"report written: {path}")
    return 0
