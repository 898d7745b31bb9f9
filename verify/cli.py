"""`compliance`: the kit's one command line.

Each sub-command is a module in `verify/commands/` with ``register(subparsers)``
that sets ``func(args) -> int``. Bad input (a `KitError`, or an `OSError` on a
path) prints one clear line on stderr and exits 2; nothing here does work itself.
"""

from __future__ import annotations

import argparse
import sys

from ref.errors import KitError
from verify.plugins import discover


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="compliance", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in discover("verify.commands"):
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KitError as exc:
        print(f"compliance {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a path the system refuses (unwritable, vanished, full disk): the user's to fix
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"compliance {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"compliance {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
