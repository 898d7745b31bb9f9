"""`orifice_law`: the peripheral resistance is not purely linear: dP = R Q + K Q|Q|.

Never: touch any hook but `outflow`.
"""

from __future__ import annotations

from verify.diagnose.base import Augmentation, Param


class OrificeLaw(Augmentation):
    name = "orifice_law"
    description = (
        "The peripheral resistance is not the nominal law: for a lumped loop with a linear (laminar) "
        "nominal resistance, an orifice-like quadratic part is added, P - P_venous = R*Q + K*Q*|Q|, so "
        "the resistance grows with flow. The pressure-flow relation is off at high and low flows, and "
        "the diastolic decay is faster at high pressure than at low pressure.")
    hooks = frozenset({"outflow"})
    bench_check = ("Run the loop at several steady flows and plot the pressure drop over the peripheral "
                   "resistance against the flow: a quadratic part shows as the drop growing faster than "
                   "the flow.")
    effect_parameters = ("K_mmHg_s2_per_mL2",)

    def parameters(self, nominal, data):
        return [Param("K_mmHg_s2_per_mL2", "mmHg s^2/mL^2", 2e-4, 0.0, 0.05,
                      "quadratic (orifice) part of the peripheral resistance", 1e-3)]

    def apply(self, hook, payload, p, ctx):
        if hook != "outflow":
            return payload
        out = dict(payload)
        out["K_mmHg_s2_per_mL2"] = payload["K_mmHg_s2_per_mL2"] + p["K_mmHg_s2_per_mL2"]
        return out


AUGMENTATION = OrificeLaw
