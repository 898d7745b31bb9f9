"""`channel_skew`: one logged channel sampled a constant time delta later than the others.

Never: resample anything but the skewed channel.
"""

from __future__ import annotations

import numpy as np

from verify.diagnose.base import Augmentation, Param


class ChannelSkew(Augmentation):
    name = "channel_skew"
    description = (
        "The logged channels are not sampled at the same instant: the skewed channel's sample at t "
        "holds the value at t - delta (delta > 0: it lags). The model shifts the channel back by "
        "interpolation. The residual it explains is proportional to that channel's derivative.")
    hooks = frozenset({"input"})
    bench_check = ("Feed one common signal to every logger channel (a step from a signal source): a skew "
                   "shows as the {channel} sample of the step arriving late or early against the others.")
    effect_parameters = ("delta_s",)

    @classmethod
    def variants(cls, nominal):
        return [cls(ch) for ch in nominal.skew_channels if ch in nominal.inputs]

    def applies_to(self, nominal):
        return "input" in nominal.hooks and bool(nominal.skew_channels)

    def parameters(self, nominal, data):
        return [Param("delta_s", "s", 1e-3, -0.05, 0.05, f"delay of {self.channel} behind the other channels",
                      5e-3)]

    def apply(self, hook, payload, p, ctx):
        if hook != "input" or self.channel not in payload:
            return payload
        x = payload[self.channel]
        n = x.size
        t = np.arange(n) * ctx.dt_s
        out = dict(payload)
        out[self.channel] = np.interp(t + float(p["delta_s"]), t, x)
        return out


AUGMENTATION = ChannelSkew
