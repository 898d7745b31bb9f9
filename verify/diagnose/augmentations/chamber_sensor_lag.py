"""`sensor_lag` on the chamber plant: ref.plant's `A_LAG_TAU_*_s` slots, one hypothesis per channel.

The plant low-passes the sensed channel (controller ADC and logger alike); the chamber nominal
lags its prediction of that channel (before gain/offset). Never: hold physics here.
"""

from __future__ import annotations

from ref.plant_params import A_LAG_TAU_AIR_s, A_LAG_TAU_DEFL_s, A_LAG_TAU_FLUID_s
from verify.diagnose.augmentations._chamber_slot import ChamberChannelSlot
from verify.diagnose.base import Param


class ChamberSensorLag(ChamberChannelSlot):
    name = "sensor_lag"
    description = ("A sensor or amplifier low-pass on one chamber channel: it reads a first-order lagged copy "
                   "(time constant tau) of the quantity, so it lags the other channels, more at high frequency. "
                   "On the fluid and deflection channels the controller follows the lagged reading.")
    slots = {"p_fluid_mmHg": A_LAG_TAU_FLUID_s, "p_air_mmHg": A_LAG_TAU_AIR_s, "w_mm": A_LAG_TAU_DEFL_s}
    channels_attr = "slot_lag_channels"
    bench_check = ("Apply a fast step to the {channel} sensor beside a fast reference (a pop test for a "
                   "pressure, a quick volume step for the laser): a low-pass shows as the channel's slower "
                   "rise.")
    effect_parameters = ("tau_s",)

    def channel_param(self) -> Param:
        return Param("tau_s", "s", 2e-3, 0.0, 0.05, f"first-order time constant of {self.channel}", 1e-3)


AUGMENTATION = ChamberSensorLag
