"""`membrane_nonlinear_elasticity`: the compliance is not linear (stiffens with pressure).

On the chamber the elastic element is the membrane; on a lumped arterial loop
it is the compliance, C(P) = C exp(-b (P - p_ref)). Never: touch any hook but
`compliance`.
"""

from __future__ import annotations

from verify.diagnose.base import Augmentation, Param


class NonlinearElasticity(Augmentation):
    name = "membrane_nonlinear_elasticity"
    description = (
        "The elastic element is not a linear spring: on the chamber, the membrane's large-deflection "
        "stress; on a lumped arterial loop, the compliance chamber (or tubing wall) stiffening with "
        "pressure, C(P) = C*exp(-b*(P - p_ref)) with b in 1/mmHg (b > 0: stiffer at high pressure). "
        "The systolic rise is steeper and the pulse larger at high pressure than a linear C predicts.")
    hooks = frozenset({"compliance"})
    bench_check = ("Fill the compliance chamber (or the tubing) in known volume steps with the loop "
                   "shut and read the pressure: stiffening shows as the pressure rising faster than linear.")
    effect_parameters = ("b_per_mmHg",)

    def parameters(self, nominal, data):
        return [Param("b_per_mmHg", "1/mmHg", 1e-3, -0.05, 0.05, "relative compliance change per mmHg", 5e-3)]

    def apply(self, hook, payload, p, ctx):
        if hook != "compliance":
            return payload
        out = dict(payload)
        out["b_per_mmHg"] = payload["b_per_mmHg"] + p["b_per_mmHg"]
        return out


AUGMENTATION = NonlinearElasticity
