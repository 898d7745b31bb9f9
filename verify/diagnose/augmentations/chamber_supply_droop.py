"""`supply_droop` on the chamber plant: ref.plant's `A_SUPPLY_DROOP_REL` slot.

Never: hold physics here (ref/plant.py reads the slot).
"""

from __future__ import annotations

from ref.plant_params import A_SUPPLY_DROOP_REL
from verify.diagnose.augmentations._chamber_slot import ChamberSlot
from verify.diagnose.base import Param


class ChamberSupplyDroop(ChamberSlot):
    name = "supply_droop"
    description = ("The supply regulator sags under flow: supply gauge pressure * (1 - d * opening). Filling slower than expected at large openings.")
    slot = A_SUPPLY_DROOP_REL
    param = Param("droop_rel", "1", 0.01, 0.0, 0.9, "relative sag of the supply gauge pressure at full supply opening", 0.02)
    bench_check = ("Put a gauge on the supply at the valve inlet and log it during a full-opening fill: "
                   "droop shows as the supply pressure sagging with the flow.")
    effect_parameters = ("droop_rel",)


AUGMENTATION = ChamberSupplyDroop
