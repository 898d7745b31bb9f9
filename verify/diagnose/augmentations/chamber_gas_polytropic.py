"""`gas_polytropic` on the chamber plant: ref.plant's `A_GAS_N_MINUS_1` slot.

Never: hold physics here (ref/plant.py reads the slot).
"""

from __future__ import annotations

from ref.plant_params import A_GAS_N_MINUS_1
from verify.diagnose.augmentations._chamber_slot import ChamberSlot
from verify.diagnose.base import Param


class ChamberGasPolytropic(ChamberSlot):
    name = "gas_polytropic"
    description = ("The air is compressed faster than heat leaves it: dP_a/dt = n (R T m_dot - P_a dVa/dt)/Va with n = 1 + n' instead of the isothermal n = 1. Air-pressure swings larger than isothermal during fast volume changes.")
    slot = A_GAS_N_MINUS_1
    param = Param("n_minus_1", "1", 0.01, -0.05, 0.4, "polytropic index minus one of the air chamber", 0.01)
    bench_check = ("With the fluid side shut, step the membrane volume fast and hold it: a polytropic index "
                   "above 1 shows as an air-pressure overshoot that relaxes over the thermal time constant, "
                   "where a slow step of the same size follows the isothermal curve.")
    effect_parameters = ("n_minus_1",)


AUGMENTATION = ChamberGasPolytropic
