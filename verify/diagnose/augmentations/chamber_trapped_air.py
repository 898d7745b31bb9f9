"""`trapped_air` on the chamber plant: ref.plant's `A_TRAPPED_AIR_m3` slot.

Never: hold physics here (ref/plant.py reads the slot).
"""

from __future__ import annotations

from ref.plant_params import A_TRAPPED_AIR_m3
from verify.diagnose.augmentations._chamber_slot import ChamberSlot
from verify.diagnose.base import Param


class ChamberTrappedAir(ChamberSlot):
    name = "trapped_air"
    description = ("An air bubble left in the hydraulic compartment: isothermal, V_b = V_b0 P_atm / (P_atm + P_f), "
                   "so part of the inflow compresses the bubble instead of moving the membrane (extra compliance: "
                   "P_f and w smoother than the membrane volume alone allows).")
    slot = A_TRAPPED_AIR_m3
    param = Param("V_b0_m3", "m^3", 2e-6, 0.0, 1e-4, "bubble volume at atmospheric pressure", 1e-6)
    bench_check = ("Bleed the hydraulic compartment (the chamber tilted, its bleed port up) and record "
                   "again: a bubble shows as air at the port, and in a static fill as extra compliance that "
                   "falls as P_f rises.")
    effect_parameters = ("V_b0_m3",)


AUGMENTATION = ChamberTrappedAir
