"""`compliance bench`: every benchmark figure the issues ask for, as one JSON object.

A benchmark group is a module in `verify/benchmarks/` with ``ORDER`` and
``run(quick: bool) -> dict`` returning figures under the keys the issues name.
A module there without ``run`` is an experiment's script (``python -m``) or its
helper, not a group, and is passed over.
Never: assert a goal here; the figures are reported as measured.
"""

from __future__ import annotations

import inspect
import time

from verify.plugins import discover


def run_benchmarks(quick: bool = False, only: list[str] | None = None) -> dict:
    results: dict = {}
    for mod in discover("verify.benchmarks"):
        name = mod.__name__.rsplit(".", 1)[-1]
        if not hasattr(mod, "run") or only and name not in only:
            continue
        t0 = time.perf_counter()
        # A group whose run() takes `explicit` runs its long part only when named in --only.
        if "explicit" in inspect.signature(mod.run).parameters:
            figures = mod.run(quick, explicit=bool(only) and name in only)
        else:
            figures = mod.run(quick)
        dup = set(figures) & set(results)
        if dup:
            raise RuntimeError(f"benchmark {name} repeats keys {sorted(dup)}")
        results.update(figures)
        results.setdefault("_wall_s", {})[name] = round(time.perf_counter() - t0, 3)
    return results
