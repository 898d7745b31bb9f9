"""`fluid_inertance`: fluid mass in the line, a pressure drop L dQ/dt in series (4-element Windkessel).

Never: touch any hook but `series`.
"""

from __future__ import annotations

from verify.diagnose.base import Augmentation, Param


class FluidInertance(Augmentation):
    name = "fluid_inertance"
    description = (
        "The mass of the fluid in the inlet line: accelerating it takes a pressure drop L*dQ/dt "
        "(L = rho*length/area) between the flowmeter and the compliance, added in series (the series "
        "form of the four-element Windkessel when Zc is present too). Its residual follows the flow's "
        "derivative: a swing at the start and at the end of systole, ringing when the line is long.")
    hooks = frozenset({"series"})
    bench_check = ("Stop the pump abruptly or tap the inlet line with the loop filled: inertance shows as "
                   "pressure ringing at a frequency set by the line and the compliance.")
    effect_parameters = ("L_mmHg_s2_per_mL",)

    def parameters(self, nominal, data):
        return [Param("L_mmHg_s2_per_mL", "mmHg s^2/mL", 1e-3, 0.0, 0.2, "inertance of the line", 5e-3)]

    def apply(self, hook, payload, p, ctx):
        if hook != "series":
            return payload
        out = dict(payload)
        out["drop_mmHg"] = payload["drop_mmHg"] + p["L_mmHg_s2_per_mL"] * payload["dq_dt_mLs2"]
        return out


AUGMENTATION = FluidInertance
