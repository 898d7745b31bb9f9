"""`pneumatic_line` on the chamber plant: ref.plant's `A_PNEU_DELAY_s` slot (transport delay).

CHOICE: only the delay is fitted. The line's dead volume (`A_PNEU_DEAD_m3`) adds to the air
volume and is the same as a change of the air volume at w = 0, which the chamber nominal
already calibrates (`v_air0_mL`): it is not identifiable apart from it.
Never: hold physics here (ref/plant.py and the chamber replay's spool grid read the slot).
"""

from __future__ import annotations

from ref.plant_params import A_PNEU_DELAY_s
from verify.diagnose.augmentations._chamber_slot import ChamberSlot
from verify.diagnose.base import Param


class ChamberPneumaticLine(ChamberSlot):
    name = "pneumatic_line"
    description = ("Tubing between the valve and the chamber: the valve acts on the chamber a transport delay T_d "
                   "late (the spool follows the command of T_d ago), so the air pressure lags the valve command.")
    slot = A_PNEU_DELAY_s
    param = Param("delay_s", "s", 2e-3, 0.0, 0.03, "transport delay of the valve's action on the chamber", 1e-3)
    bench_check = ("Step the valve command with the chamber at rest and log both: a line shows as dead time "
                   "before the air pressure moves, shrinking with a shorter line.")
    effect_parameters = ("delay_s",)


AUGMENTATION = ChamberPneumaticLine
