"""`membrane_viscoelasticity` on the chamber plant: ref.plant's `A_VISCO_Pa_s_per_m3` slot.

Never: hold physics here (ref/plant.py reads the slot).
"""

from __future__ import annotations

from ref.plant_params import A_VISCO_Pa_s_per_m3
from verify.diagnose.augmentations._chamber_slot import ChamberSlot
from verify.diagnose.base import Param


class ChamberMembraneViscoelasticity(ChamberSlot):
    name = "membrane_viscoelasticity"
    description = ("Latex damping of the membrane: the pressure across it gains a viscous term, P_f - P_a = k w/A0 + "
                   "R_v dVm/dt, in phase with the membrane flow Q_in - Q_out (the outflow sees the extra pressure "
                   "too); PV loops open.")
    slot = A_VISCO_Pa_s_per_m3
    param = Param("R_v_Pa_s_per_m3", "Pa s/m^3", 1e5, 0.0, 2e8,
                  "viscous resistance of the membrane: P_f - P_a gains R_v dVm/dt", 1e5)
    bench_check = ("Cycle the membrane volume with the outlet shut, slowly and then fast: latex damping "
                   "shows as a P_f - P_a loop that opens with the rate; a static curve has none.")
    effect_parameters = ("R_v_Pa_s_per_m3",)


AUGMENTATION = ChamberMembraneViscoelasticity
