"""`sensor_gain_offset`: a transducer's gain error g and offset o on one output channel.

Applies only to channels the nominal lists as gain-identifiable: a gain on the
one pressure of a Windkessel is absorbed by R, C and P_venous. Never: touch
other channels.
"""

from __future__ import annotations

from verify.diagnose.base import Augmentation, Param


class SensorGainOffset(Augmentation):
    name = "sensor_gain_offset"
    description = (
        "A pressure transducer's calibration error: the channel reads (1+g)*P + o. The residual it "
        "explains is proportional to the pressure (gain) or constant (offset) on one channel only. "
        "It is identifiable only where another channel pins the scale: with one pressure and one flow, "
        "R, C and the reservoir pressure absorb any gain and offset exactly.")
    hooks = frozenset({"output"})
    bench_check = ("Check the {channel} transducer against a reference (a water column or a calibrated "
                   "gauge) at two pressures: a gain or offset error shows directly.")
    effect_parameters = ("gain", "offset_mmHg")

    @classmethod
    def variants(cls, nominal):
        return [cls(ch) for ch in nominal.gain_identifiable_channels]

    def applies_to(self, nominal):
        return "output" in nominal.hooks and bool(nominal.gain_identifiable_channels)

    def why_not(self, nominal):
        if not nominal.gain_identifiable_channels:
            return (f"not identifiable in {nominal.name}: a gain or offset on its channels maps exactly onto "
                    "its own parameters")
        return super().why_not(nominal)

    def parameters(self, nominal, data):
        return [Param("gain", "1", 0.0, -0.3, 0.3, f"relative gain error of {self.channel}", 0.01),
                Param("offset_mmHg", "mmHg", 0.0, -30.0, 30.0, f"offset of {self.channel}", 1.0)]

    def apply(self, hook, payload, p, ctx):
        if hook != "output" or self.channel not in payload:
            return payload
        out = dict(payload)
        out[self.channel] = (1.0 + p["gain"]) * payload[self.channel] + p["offset_mmHg"]
        return out


AUGMENTATION = SensorGainOffset
