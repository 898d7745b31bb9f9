"""`membrane_nonlinear_elasticity` on the chamber plant: ref.plant's `A_ELASTIC_K3_Pa_per_mm3` slot.

Never: hold physics here (ref/plant.py reads the slot).
"""

from __future__ import annotations

from ref.plant_params import A_ELASTIC_K3_Pa_per_mm3
from verify.diagnose.augmentations._chamber_slot import ChamberSlot
from verify.diagnose.base import Param


class ChamberMembraneNonlinearElasticity(ChamberSlot):
    name = "membrane_nonlinear_elasticity"
    description = ("Large-deflection membrane stress left out of the weak linear spring: an elastic pressure k3*w^3 (Pa, w in mm) added to P_f - P_a. Shows in P_f - P_a rising with deflection, at large volumes.")
    slot = A_ELASTIC_K3_Pa_per_mm3
    param = Param("k3_Pa_per_mm3", "Pa/mm^3", 1e-3, -0.5, 0.5, "cubic elastic pressure coefficient, P_f - P_a = k w/A0 + k3 w^3", 2e-3)
    bench_check = ("Static membrane curve: with the air side vented and the outlet shut, inject known fluid "
                   "volumes and read P_f - P_a; a large-deflection stiffening shows as the pressure rising "
                   "faster than linear at the largest deflections.")
    effect_parameters = ("k3_Pa_per_mm3",)


AUGMENTATION = ChamberMembraneNonlinearElasticity
