"""What one Windkessel diagnosis of an FDA MCL file says, as one flat row (for the report and the excerpt check).

Never: diagnose here; it reads a `diagnosis.json` dict (``Diagnosis.to_json()``).
"""

from __future__ import annotations

# The nominal's fitted parameters, in the row's "WK2 R, C, P_venous" cell.
_WK2 = ("R_mmHg_s_per_mL", "C_mL_per_mmHg", "P_venous_mmHg")


def verdict_row(d: dict, channel: str = "p_central_mmHg") -> dict:
    """The families named in order, the held-out rms before and after (mmHg) and its change, the
    beat-averaged change, the chi-square per bin left unexplained (0 when nothing is), and the nominal
    parameters fitted alone."""
    fit = d["fit"]
    p = d["parameters"]["nominal_only"]
    return {
        "effect": d["effect"], "in order": ", ".join(d["effects"]) or "none",
        "held-out rms before (mmHg)": fit["heldout_before"][channel],
        "after (mmHg)": fit["heldout_after"][channel],
        "held-out change": f"{fit['heldout_rms_change_pct'][channel]:+.1f} %",
        "beat-averaged change": f"{fit['heldout_beat_averaged_change_pct'][channel]:+.1f} %",
        "remaining chi2/bin": (d["unexplained"][channel]["chi2_per_bin"] if d["unexplained"] else 0.0),
        "WK2 R, C, P_venous": ", ".join(f"{p[k]['value']:.3g}" for k in _WK2),
    }
