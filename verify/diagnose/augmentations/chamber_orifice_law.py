"""`orifice_law` on the chamber plant: ref.plant's `A_ORIF_LAMINAR_Pa_s_per_m3` slot.

Never: hold physics here (ref/plant.py reads the slot).
"""

from __future__ import annotations

from ref.plant_params import A_ORIF_LAMINAR_Pa_s_per_m3
from verify.diagnose.augmentations._chamber_slot import ChamberSlot
from verify.diagnose.base import Param


class ChamberOrificeLaw(ChamberSlot):
    name = "orifice_law"
    description = ("The peripheral resistance is not purely quadratic: a laminar term, dP = R_lin*Q + rho/(2 A_eq^2)*Q|Q|. The pressure-flow relation is off at low flows.")
    slot = A_ORIF_LAMINAR_Pa_s_per_m3
    param = Param("R_lin_Pa_s_per_m3", "Pa s/m^3", 1e6, 0.0, 1e9, "laminar part of the peripheral resistance, dP = R_lin Q + rho/(2A^2) Q|Q|", 1e7)
    bench_check = ("Run the outlet at several steady flows (pump at constant flow, or a head tank) and plot "
                   "the pressure drop against the flow: a laminar part shows as a linear term that dominates "
                   "at low flows, where a pure orifice is quadratic.")
    effect_parameters = ("R_lin_Pa_s_per_m3",)


AUGMENTATION = ChamberOrificeLaw
