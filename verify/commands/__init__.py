"""One module per `compliance` sub-command (see verify/cli.py), and the argument checks they share."""

from __future__ import annotations

from ref.errors import KitError

SEED_MAX = 2**32 - 1  # a schedule file's own seed range (ref.schedule); numpy takes larger, nothing needs them


def check_seed(seed: int) -> int:
    """``--seed`` within 0..SEED_MAX, or KitError naming it (checked before any run)."""
    if not 0 <= seed <= SEED_MAX:
        raise KitError(f"seed must lie in 0..{SEED_MAX}", field="--seed", value=seed)
    return seed
