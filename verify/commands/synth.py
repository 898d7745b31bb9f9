"""`compliance synth --effect NAME --seed N --out DIR`: a synthetic bench recording with one concealed effect.

Writes DIR/recording.csv + recording.json (or .parquet/.tdms) and DIR/truth.json
(the planted effect; the diagnosis never reads it). Never: do the synthesis here
(``verify.synth``).
"""

from __future__ import annotations

import argparse

ORDER = 61


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("synth", help="make a synthetic bench recording with one concealed effect (or none)")
    p.add_argument("--effect", required=True, metavar="NAME", help="effect family of effects.md, or 'none'")
    p.add_argument("--seed", type=int, default=0, help="seed of operating conditions, parameters and noise")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--format", default="csv", choices=("csv", "parquet", "tdms"), help="recording format")
    p.add_argument("--duration", type=float, default=60.0, metavar="S", help="recorded seconds (default 60)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from verify.synth import check_effect, synthesize, write_synth

    check_effect(args.effect)
    s = synthesize(args.effect, args.seed, args.duration)
    path = write_synth(s, args.out, args.format)
    t = s.truth
    size = t.get("size_rel_noise", 0.0)
    left = (f", {t['footprint_rel_noise_refit']:.2f} x noise left after a recalibration"
            + (f" ({t['footprint_beat_rel_noise_refit']:.2f} once a quadratic per beat is taken out)"
               if t.get("footprint_beat_rel_noise_refit") is not None else "")
            + (" (enlarged: a recalibration absorbs most of it)" if t.get("footprint_enlarged") else "")
            if "footprint_rel_noise_refit" in t else "")
    print(f"wrote {path} ({len(s.recording)} rows) and {path.parent / 'truth.json'}; effect {args.effect}"
          + (f", imprint {size:.2f} x noise{left}" if args.effect != "none" else ""))
    return 0
