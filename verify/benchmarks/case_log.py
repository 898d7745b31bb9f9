"""A benchmark's case log: JSON lines, one whole row per finished case, so that a stopped run resumes.

``open_log`` checks the log can be written before the first case (a log that cannot be written was
otherwise found only when the first case, minutes in, tried to append) and gives the rows it already
holds by their key; ``append`` adds one row whole. The benchmarks that run cases (``diagnose_chamber``,
``chamber_pairs``, ``chamber_synth_experiment.map_committed`` and those built on it) keep their own
pools and rows and share this.

Never: score or diagnose (the benchmarks do), or rewrite a line already in the log.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Callable, Hashable, Sequence


def open_log(log: str | Path | None, key: Callable[[dict], Hashable], keys: Sequence[str] | None = None,
             accept: Callable[[dict], bool] = lambda r: True) -> dict:
    """The rows ``log`` holds (none if it does not exist yet, or no log is given), by ``key(row)``, those
    ``accept`` takes; ``keys``: the fields a row needs (``diagnose_chamber.read_log``'s default without).
    A log that cannot become a file is an error naming it (field 'case log'), before any case runs."""
    from ref.atomic import check_out_file
    from verify.benchmarks.diagnose_chamber import read_log

    if not log:
        return {}
    check_out_file(log, field="case log")
    if not os.path.exists(log):
        return {}
    rows = read_log(log) if keys is None else read_log(log, keys)
    return {key(r): r for r in rows if accept(r)}


def append(log: str | Path | None, row: dict) -> None:
    """Append ``row`` to ``log`` as one whole line (nothing without a log)."""
    if log:
        with open(log, "a") as fh:
            fh.write(json.dumps(row) + "\n")
