"""`air_leak` on the chamber plant: ref.plant's `A_AIR_LEAK_C` slot.

Never: hold physics here (ref/plant.py reads the slot).
"""

from __future__ import annotations

from ref.plant_params import A_AIR_LEAK_C
from verify.diagnose.augmentations._chamber_slot import ChamberSlot
from verify.diagnose.base import Param


class ChamberAirLeak(ChamberSlot):
    name = "air_leak"
    description = ("The air chamber leaks to atmosphere through an ISO 6358 conductance C_leak: a steady bias of the valve command toward supply and a slow air-pressure decay while the valve is shut.")
    slot = A_AIR_LEAK_C
    param = Param("leak_C_m3_per_s_Pa", "m^3/(s Pa)", 1e-11, 0.0, 5e-9, "sonic conductance of a leak to atmosphere", 2e-11)
    bench_check = ("Disable the controller and shut the valve with the air chamber held above atmosphere: a leak "
                   "shows as the air pressure decaying toward atmosphere; soapy water on the fittings finds it.")
    effect_parameters = ("leak_C_m3_per_s_Pa",)


AUGMENTATION = ChamberAirLeak
