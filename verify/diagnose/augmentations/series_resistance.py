"""`series_resistance`: a resistance Zc in series with the compliance (3-element Windkessel).

Never: touch any hook but `series`.
"""

from __future__ import annotations

from verify.diagnose.base import Augmentation, Param


class SeriesResistance(Augmentation):
    name = "series_resistance"
    description = (
        "A resistance in series with the compliance, between the flowmeter and the pressure tap: the "
        "characteristic impedance Zc of the proximal line (or a narrowing). The tap reads "
        "P = Pc + Zc*Q_in, so the residual it explains is in phase with the inflow and largest at the "
        "systolic upstroke. With Zc the two-element Windkessel becomes the three-element one.")
    hooks = frozenset({"series"})
    bench_check = ("Add a pressure tap at the compliance chamber beside the one in use: a series "
                   "resistance shows as a difference between the two in phase with the inflow.")
    effect_parameters = ("Zc_mmHg_s_per_mL",)

    def parameters(self, nominal, data):
        return [Param("Zc_mmHg_s_per_mL", "mmHg s/mL", 0.01, 0.0, 2.0, "series (characteristic) resistance", 0.02)]

    def apply(self, hook, payload, p, ctx):
        if hook != "series":
            return payload
        out = dict(payload)
        out["drop_mmHg"] = payload["drop_mmHg"] + p["Zc_mmHg_s_per_mL"] * payload["q_mLs"]
        return out


AUGMENTATION = SeriesResistance
