"""`series_resistance` on the chamber plant: ref.plant's `A_SERIES_R_Pa_s_per_m3` slot.

Never: hold physics here (ref/plant.py reads the slot).
"""

from __future__ import annotations

from ref.plant_params import A_SERIES_R_Pa_s_per_m3
from verify.diagnose.augmentations._chamber_slot import ChamberSlot
from verify.diagnose.base import Param


class ChamberSeriesResistance(ChamberSlot):
    name = "series_resistance"
    description = ("A resistance in series with the compliance between the flowmeter and the fluid pressure tap: the tap reads P_f + R_s*Q_in, a residual in phase with the inflow, largest at the systolic upstroke.")
    slot = A_SERIES_R_Pa_s_per_m3
    param = Param("R_s_Pa_s_per_m3", "Pa s/m^3", 1e4, -1e7, 1e8, "resistance between the flowmeter and the fluid tap: the tap reads P_f + R_s Q_in", 1e5)
    bench_check = ("Add a pressure tap at the chamber wall beside the fluid tap (or move the tap): a series "
                   "resistance shows as a difference between the two in phase with the inflow.")
    effect_parameters = ("R_s_Pa_s_per_m3",)


AUGMENTATION = ChamberSeriesResistance
