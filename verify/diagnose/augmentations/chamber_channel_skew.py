"""`channel_skew` on the chamber plant: ref.plant_params' `A_SKEW_*_s` slots, one hypothesis per channel.

The plant's logger samples a skewed channel s after the logger instant (ref.closed_loop); the
chamber nominal shifts its prediction of that channel by s. Never: hold physics here.
"""

from __future__ import annotations

from ref.plant_params import A_SKEW_AIR_s, A_SKEW_DEFL_s, A_SKEW_FLUID_s
from verify.diagnose.augmentations._chamber_slot import ChamberChannelSlot
from verify.diagnose.base import Param


class ChamberChannelSkew(ChamberChannelSlot):
    name = "channel_skew"
    description = ("One logged chamber channel is not sampled at the logger instant but s later (s < 0: earlier): "
                   "a residual s dx/dt proportional to that channel's derivative. The controller's ADC is not "
                   "affected.")
    slots = {"p_fluid_mmHg": A_SKEW_FLUID_s, "p_air_mmHg": A_SKEW_AIR_s, "w_mm": A_SKEW_DEFL_s}
    channels_attr = "slot_skew_channels"
    bench_check = ("Feed one common signal to every logger channel (a step from a signal source, or tap the "
                   "chamber with the pump stopped): a skew shows as the {channel} sample of the step arriving "
                   "late or early against the others.")
    effect_parameters = ("skew_s",)

    def channel_param(self) -> Param:
        return Param("skew_s", "s", 0.0, -0.01, 0.01, f"sampling offset of {self.channel} (+: late)", 5e-4)


AUGMENTATION = ChamberChannelSkew
