"""`valve_asymmetry` on the chamber plant: ref.plant's `A_EXHAUST_C_REL` slot.

Never: hold physics here (ref/plant.py reads the slot).
"""

from __future__ import annotations

from ref.plant_params import A_EXHAUST_C_REL
from verify.diagnose.augmentations._chamber_slot import ChamberSlot
from verify.diagnose.base import Param


class ChamberValveAsymmetry(ChamberSlot):
    name = "valve_asymmetry"
    description = ("Exhaust and supply conductances differ: the exhaust path's conductance is C (1 + r). Different behaviour while venting than while filling.")
    slot = A_EXHAUST_C_REL
    param = Param("exhaust_rel", "1", 0.0, -0.8, 2.0, "relative error of the exhaust conductance (exhaust C = C (1 + this))", 0.05)
    bench_check = ("Fill and then vent the sealed air chamber with the command the same distance either side "
                   "of the dead band: different supply and exhaust conductances show as different pressure rates.")
    effect_parameters = ("exhaust_rel",)


AUGMENTATION = ChamberValveAsymmetry
