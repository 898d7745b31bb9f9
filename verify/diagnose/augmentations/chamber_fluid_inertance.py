"""`fluid_inertance` on the chamber plant: ref.plant's `A_INERTANCE_Pa_s2_per_m3` slot.

The outlet flow becomes a state of the replay (quasi-static at each window start). CHOICE: the
lower bound 1e6 Pa s^2/m^3 keeps the outlet line's time constant L / (dP_orifice/dQ) above the
replay's Heun step (3.9 ms) at the bench's flows; below it the replay would be unstable.
Never: hold physics here (ref/plant.py reads the slot).
"""

from __future__ import annotations

from ref.plant_params import A_INERTANCE_Pa_s2_per_m3
from verify.diagnose.augmentations._chamber_slot import ChamberSlot
from verify.diagnose.base import Param


class ChamberFluidInertance(ChamberSlot):
    name = "fluid_inertance"
    description = ("Fluid mass in the outlet line: L dQ_out/dt = P_f - P_res - dP_orifice(Q_out), so the outflow "
                   "lags the chamber pressure and P_f rings after systole begins and ends.")
    slot = A_INERTANCE_Pa_s2_per_m3
    param = Param("L_Pa_s2_per_m3", "Pa s^2/m^3", 3e6, 1e6, 2e8, "inertance of the outlet line (rho * length / area)",
                  1e6)
    bench_check = ("Close the outlet clamp abruptly with the pump stopped, or tap the outlet line: inertance "
                   "shows as P_f ringing at a frequency set by the line's inertance and the chamber's "
                   "compliance; a shorter or wider line lowers it.")
    effect_parameters = ("L_Pa_s2_per_m3",)


AUGMENTATION = ChamberFluidInertance
