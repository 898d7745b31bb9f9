"""`compliance synth --effect NAME --seed N --out DIR`: a synthetic bench recording with one concealed effect
(or two: `--effect A --effect B`, for the forward search).

Writes DIR/recording.csv + recording.json (or .parquet/.tdms) and DIR/truth.json
(the planted effect; the diagnosis never reads it). Never: do the synthesis here
(``verify.synth``).
"""

from __future__ import annotations

import argparse

ORDER = 61


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("synth", help="make a synthetic bench recording with one concealed effect (or none, or two)")
    p.add_argument("--effect", required=True, metavar="NAME", action="append",
                   help="effect family of effects.md, or 'none'; given twice, two different families planted together")
    p.add_argument("--seed", type=int, default=0, help="seed of operating conditions, parameters and noise")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--format", default="csv", choices=("csv", "parquet", "tdms"), help="recording format")
    p.add_argument("--duration", type=float, default=60.0, metavar="S", help="recorded seconds (default 60)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ref.errors import KitError
    from verify.synth import check_effect, synthesize, synthesize_pair, write_synth

    from ref.atomic import check_out_dir
    from verify.commands import check_seed

    check_out_dir(args.out)
    check_seed(args.seed)
    effects = list(args.effect)
    if len(effects) > 2:
        raise KitError("at most two effects are planted together", field="--effect", value=", ".join(effects))
    for e in effects:
        check_effect(e)
    if len(effects) == 2:
        s = synthesize_pair(effects[0], effects[1], args.seed, args.duration)
        planted = s.truth["planted"]
    else:
        s = synthesize(effects[0], args.seed, args.duration)
        planted = [s.truth] if effects[0] != "none" else []
    path = write_synth(s, args.out, args.format)
    print(f"wrote {path} ({len(s.recording)} rows) and {path.parent / 'truth.json'}; effect {' + '.join(effects)}"
          + "".join(f"; {e}: {_sizes(t)}" if len(planted) > 1 else f", {_sizes(t)}"
                    for e, t in zip(effects, planted)))
    return 0


def _sizes(t: dict) -> str:
    """How large a planted effect is, and what a recalibration leaves of it."""
    left = (f", {t['footprint_rel_noise_refit']:.2f} x noise left after a recalibration"
            + (f" ({t['footprint_beat_rel_noise_refit']:.2f} once a quadratic per beat is taken out)"
               if t.get("footprint_beat_rel_noise_refit") is not None else "")
            + (" (enlarged: a recalibration absorbs most of it)" if t.get("footprint_enlarged") else "")
            if "footprint_rel_noise_refit" in t else "")
    return f"imprint {t.get('size_rel_noise', 0.0):.2f} x noise{left}"
