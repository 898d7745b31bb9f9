"""`sensor_gain_offset` on the chamber plant: a transducer's gain and offset slots of ref.plant_params.

One hypothesis per measured channel (fluid, air, deflection). The chamber
nominal applies the slots in its measurement layer. Never: hold physics here.
"""

from __future__ import annotations

import numpy as np

from ref.plant_params import (A_GAIN_REL_AIR, A_GAIN_REL_DEFL, A_GAIN_REL_FLUID, A_OFFSET_AIR_mmHg,
                              A_OFFSET_DEFL_mm, A_OFFSET_FLUID_mmHg)
from verify.diagnose.augmentations._chamber_slot import ChamberSlot
from verify.diagnose.base import Param

SLOTS = {"p_fluid_mmHg": (A_GAIN_REL_FLUID, A_OFFSET_FLUID_mmHg, "mmHg", 1.0),
         "p_air_mmHg": (A_GAIN_REL_AIR, A_OFFSET_AIR_mmHg, "mmHg", 1.0),
         "w_mm": (A_GAIN_REL_DEFL, A_OFFSET_DEFL_mm, "mm", 0.1)}


class ChamberSensorGainOffset(ChamberSlot):
    name = "sensor_gain_offset"
    description = ("A transducer's calibration error on one channel: it reads (1+g)*x + o. On the chamber the "
                   "fluid channel also feeds the controller, which then follows the wrong reading; the residual "
                   "it explains is pressure-proportional (gain) or constant (offset) on that channel.")
    bench_check = ("Check the {channel} transducer against a reference (a water column or a calibrated "
                   "gauge) at two pressures: a gain or offset error shows directly.")
    bench_checks_by_channel = {"w_mm": "Calibrate the laser with known injected volumes (compliance membrane "
                                         "--calibrate): a gain error on w_mm shows as a fitted slope off the "
                                         "nominal, an offset as a reading at zero volume."}
    effect_parameters = ("gain",)

    @classmethod
    def variants(cls, nominal):
        if "plant_aug" not in nominal.hooks:
            return []
        return [cls(ch) for ch in getattr(nominal, "slot_gain_channels", ()) if ch in SLOTS]

    def parameters(self, nominal, data):
        _, _, unit, sc = SLOTS[self.channel]
        return [Param("gain", "1", 0.0, -0.3, 0.3, f"relative gain error of {self.channel}", 0.01),
                Param("offset", unit, 0.0, -30.0 * sc, 30.0 * sc, f"offset of {self.channel}", sc)]

    def apply(self, hook, payload, p, ctx):
        if hook != "plant_aug":
            return payload
        gs, os_, _, _ = SLOTS[self.channel]
        out = np.array(payload, dtype=float)
        out[gs] += float(p["gain"])
        out[os_] += float(p["offset"])
        return out


AUGMENTATION = ChamberSensorGainOffset
