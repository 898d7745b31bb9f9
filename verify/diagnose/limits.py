"""What a recording leaves room for: 95 % bounds on the effect parameters of the families a diagnosis did not name.

A `none` says no family passed the naming tests, not that every effect is absent. A bench engineer's next
question is how large each left-out effect could be and still not be named, and the fit of each family already
answers it: its effect parameter with the Jacobian's uncertainty (``Engine.fit``: inflated by the residual's
correlation time, the nominal's parameters fitted with it). The bound is statistical only; a bias of the nominal
is not in it, and ``verify.benchmarks.chamber_limits`` measures on synthetic records how often it holds the truth.

CHOICE: a parameter whose range lies on one side of 0 (a physics that fixes its sign: a leak conductance, a
laminar resistance, a delay; the fluid inertance's starts just above 0) gets a one-sided 95 % upper limit,
max(value, lower) + 1.645 sigma; any other (a gain, an asymmetry) the two-sided value +- 1.96 sigma. Both are
clipped to the parameter's range.
Never: name, rank or change a verdict (the naming tests do that).
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

from verify.diagnose.base import Param

Z_ONE_SIDED_95 = 1.6448536269514722
Z_TWO_SIDED_95 = 1.959963984540054


def bound_95(value: float, sigma: float | None, p: Param, two_sided: bool = False) -> dict:
    """The 95 % interval of one fitted effect parameter (see the module's CHOICE; ``two_sided`` for a named
    effect's parameter, whose size is the question rather than its limit); None bounds when its sigma is not
    finite (a singular Jacobian)."""
    one_sided = p.lower >= 0.0 and not two_sided
    ok = sigma is not None and math.isfinite(sigma) and math.isfinite(value)
    if not ok:
        lo = hi = None
    elif one_sided:
        lo, hi = p.lower, min(max(value, p.lower) + Z_ONE_SIDED_95 * sigma, p.upper)
    else:
        lo = max(value - Z_TWO_SIDED_95 * sigma, p.lower)
        hi = min(value + Z_TWO_SIDED_95 * sigma, p.upper)
    return {"value": value, "sigma": sigma, "lower_95": lo, "upper_95": hi, "one_sided": one_sided,
            "unit": p.unit, "description": p.description}


def holds(b: Mapping, true: float) -> bool | None:
    """Whether a bound of ``bound_95`` holds ``true`` (None when it has no bounds)."""
    if b["lower_95"] is None or b["upper_95"] is None:
        return None
    return bool(b["lower_95"] <= true <= b["upper_95"])


def family_bounds(key: str, family: str, variant: str, step: int, names: Sequence[str], params: Sequence[Param],
                  theta: Mapping[str, float], sigma: Mapping[str, float], effect_parameters: Sequence[str]) -> dict:
    """One family hypothesis's row: a bound per effect parameter (its nuisance parameters, such as a gain's
    offset, are left out), from the fit of forward-search step ``step``."""
    out = {}
    for n, p in zip(names, params):
        if not n.startswith(key + "."):
            continue
        pname = n.split(".", 1)[1]
        if effect_parameters and pname not in effect_parameters:
            continue
        out[pname] = bound_95(float(theta[n]), sigma.get(n), p)
    return {"key": key, "family": family, "variant": variant, "step": int(step), "parameters": out}
