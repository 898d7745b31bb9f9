"""`valve_hysteresis` on the chamber plant: ref.plant's `A_VALVE_BACKLASH_mV` slot.

The chamber replay passes the logged commands through the same play (ref.plant.advance_tick).
Never: hold physics here.
"""

from __future__ import annotations

from ref.plant_params import A_VALVE_BACKLASH_mV
from verify.diagnose.augmentations._chamber_slot import ChamberSlot
from verify.diagnose.base import Param


class ChamberValveHysteresis(ChamberSlot):
    name = "valve_hysteresis"
    description = ("Spool backlash (stiction): the spool follows the command through a play of width b, "
                   "u_b = clamp(u_b, u - b/2, u + b/2), so after each command reversal the valve does not move "
                   "until the command has travelled b: flat spots in the air pressure.")
    slot = A_VALVE_BACKLASH_mV
    param = Param("backlash_mV", "mV", 10.0, 0.0, 400.0, "total width of the valve's play, in command mV", 10.0)
    bench_check = ("Sweep the valve command slowly up and down with the air chamber sealed: backlash shows "
                   "as a band after each reversal where the air pressure does not move.")
    effect_parameters = ("backlash_mV",)


AUGMENTATION = ChamberValveHysteresis
