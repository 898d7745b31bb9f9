"""How much held-out structure the chamber diagnosis leaves on recordings WITHOUT any effect, and why.

The naming threshold (thresholds/chamber.json) is set above the largest held-out
improvement a family buys on no-effect recordings; a family can buy only what the
nominal leaves. This module measures what it leaves, on one no-effect synthetic
recording at a time, as the held-out chi-square per phase bin of the beat-averaged
residual (1 = the noise floor of the average; ``Engine.metrics``), for four
nominals of the same recording:

- ``fitted``: the diagnosis's own calibration (least squares on the training beats);
- ``truth``: the synthesis's true (estimate) parameters, nothing fitted;
- ``fitted_clean_inputs`` / ``truth_clean_inputs``: the same seed synthesised without
  the logger-only noise on the replay's inputs (flowmeter on q_in, read-back on
  u_valve), everything else equal (``verify.synth.synthesize(logger_input_noise=False)``).

``fitted`` far above ``truth`` says the calibration, not the replay's physics, leaves
the structure; ``fitted`` falling to ``fitted_clean_inputs`` says the noisy inputs bias
the calibration (errors in variables). The truth is read only to score.
Never: run at diagnosis time, or change a threshold.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from verify.diagnose.engine import Engine

# the chamber nominal's calibrated parameters and the synthesis's truth key for each
TRUTH_KEYS = {"v_air0_mL": "v_air0_mL", "valve_C_m3_per_s_Pa": "sonic_conductance_m3_per_s_Pa",
              "deadband_lo_mV": "deadband_lo_mV", "deadband_hi_mV": "deadband_hi_mV",
              "orifice_area_in2": "orifice_area_in2", "spool_tau_s": "spool_tau_s"}


def truth_theta(truth: dict) -> dict[str, float]:
    """The chamber nominal's parameter values the synthesis used (its perturbed bench)."""
    values = truth["perturbed"]["values"]
    return {name: float(values[key]) for name, key in TRUTH_KEYS.items()}


def _chi2(engine: Engine, theta: dict) -> dict[str, float]:
    return engine.evaluate(theta, []).metrics["chi2_heldout"]


def _engine(syn):
    from ref.recording import Recording
    from verify.diagnose.nominal.chamber import Chamber

    nominal = Chamber()
    return Engine(nominal, nominal.prepare(Recording(syn.recording, syn.sidecar, f"synth-none-{syn.truth['seed']}")))


def null_floor(seed: int, duration_s: float = 60.0, channels: Sequence[str] = ("p_fluid_mmHg", "p_air_mmHg")
               ) -> dict:
    """The four held-out chi-squares (worst of ``channels``) of one no-effect recording, and the
    fitted/true parameter ratios."""
    from verify.synth import synthesize

    out: dict = {"seed": int(seed), "duration_s": float(duration_s)}
    for tag, clean in (("", False), ("_clean_inputs", True)):
        syn = synthesize("none", seed, duration_s, logger_input_noise=not clean)
        eng = _engine(syn)
        fit = eng.fit([])
        true = truth_theta(syn.truth)
        out[f"fitted{tag}"] = max(fit.metrics["chi2_heldout"][ch] for ch in channels)
        out[f"truth{tag}"] = max(_chi2(eng, true)[ch] for ch in channels)
        out[f"fit_over_truth{tag}"] = {k: fit.theta[k] / true[k] for k in true}
    return out


def null_floors(seeds: Sequence[int], duration_s: float = 60.0) -> dict:
    """``null_floor`` for each seed and the medians of the four chi-squares."""
    rows = [null_floor(s, duration_s) for s in seeds]
    med = {k: float(np.median([r[k] for r in rows]))
           for k in ("fitted", "truth", "fitted_clean_inputs", "truth_clean_inputs")}
    return {"rows": rows, "median": med}
