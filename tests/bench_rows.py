"""A chamber-benchmark log row for the tests that score, resume or reuse rows (the fields
``verify.benchmarks.diagnose_chamber.case_row`` writes), and a stand-in for the case runner. Not a test module."""

from __future__ import annotations

from typing import Callable


def bench_row(effect: str, seed: int, named: str | None = None, **fields) -> dict:
    """A row of a planted ``effect`` answered ``named`` (the effect itself unless given); ``fields`` override
    or add any field (``size_rel_noise``, ``duration_s``, ``truth_parameters``, footprint figures ...).
    A correctly named effect has its parameters within 20 %."""
    named = effect if named is None else named
    row = {"effect": effect, "seed": seed, "named": named, "effects": [] if named == "none" else [named],
           "correct": named == effect, "size_rel_noise": 0.5, "seconds": 1.0, "duration_s": 20.0,
           "operating_redraws": 0, "footprint_enlarged": False,
           "param_ok": True if named == effect and effect != "none" else None, "truth_parameters": {},
           "ranking": None}
    row.update(fields)
    return row


def answering_none(ran: list) -> Callable:
    """A stand-in for ``bench_cases.run_cases`` that diagnoses nothing: each case is recorded in ``ran`` and
    reported to ``progress`` as answered ``none``."""
    def run_cases(todo, dur, workers=None, progress=None):
        ran.extend(todo)
        for eff, seed in todo:
            progress({"effect": eff, "seed": seed, "named": "none", "effects": [], "parameters": {"final": {}},
                      "timing_s": 1.0, "truth": {"size_rel_noise": 0.4, "duration_s": dur, "parameters": {}}})

    return run_cases
