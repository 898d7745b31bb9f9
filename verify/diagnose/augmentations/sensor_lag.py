"""`sensor_lag`: a first-order low-pass (time constant tau) on one measured channel.

One hypothesis per channel the nominal lists in `lag_channels`: on an input
the sensor's lag is undone (first-order lead, Q = Qm + tau dQm/dt); on an
output the prediction is passed through the lag. Never: touch other channels.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from verify.diagnose.base import Augmentation, Param


@njit(cache=True)
def _lag_windows(x, tau, dt, starts, ends, out):  # pragma: no cover
    """Tustin first-order lag of x inside each window, starting settled at the window's first value."""
    a = (2.0 * tau - dt) / (2.0 * tau + dt)
    c = dt / (2.0 * tau + dt)
    for w in range(starts.size):
        i0 = starts[w]
        i1 = ends[w]
        y = x[i0]
        out[i0] = y
        for i in range(i0, i1 - 1):
            y = a * y + c * (x[i] + x[i + 1])
            out[i + 1] = y


class SensorLag(Augmentation):
    name = "sensor_lag"
    description = (
        "A sensor or amplifier low-pass filter on one channel: the channel reads a first-order lagged "
        "copy (time constant tau) of the quantity, so it lags the others, more at high frequency. On "
        "the flow input the lag is undone before the model sees the flow; on a pressure output the "
        "prediction is lagged. In the FDA database the flow was low-passed at 10 Hz and the pressures "
        "at 55 Hz, so the channels do not share one bandwidth.")
    hooks = frozenset({"input", "output"})
    bench_check = ("Apply a fast step to the {channel} sensor beside a fast reference (a pop test for a "
                   "pressure transducer, a fast valve closure for a flowmeter): a low-pass shows as the channel's "
                   "slower rise.")
    effect_parameters = ("tau_s",)

    @classmethod
    def variants(cls, nominal):
        return [cls(ch) for ch in nominal.lag_channels if cls(ch).applies_to(nominal)]

    def applies_to(self, nominal):
        if self.channel is None:
            return bool(nominal.lag_channels)
        hook = "input" if self.channel in nominal.inputs else "output"
        return hook in nominal.hooks and self.channel in nominal.lag_channels

    def why_not(self, nominal):
        return "" if self.applies_to(nominal) else f"{nominal.name} lists no channel for a sensor lag"

    def parameters(self, nominal, data):
        return [Param("tau_s", "s", 3e-3, 0.0, 0.1, f"first-order time constant of {self.channel}", 5e-3)]

    def apply(self, hook, payload, p, ctx):
        tau = float(p["tau_s"])
        if hook == "input" and self.channel in payload:
            out = dict(payload)
            x = payload[self.channel]
            out[self.channel] = x + tau * np.gradient(x, ctx.dt_s)
            return out
        if hook == "output" and self.channel in payload:
            out = dict(payload)
            x = payload[self.channel]
            y = np.full_like(x, np.nan)
            starts = np.array([w[0] for w in ctx.windows], dtype=np.int64)
            ends = np.array([w[1] for w in ctx.windows], dtype=np.int64)
            if tau <= 0:
                return payload
            _lag_windows(np.ascontiguousarray(x), tau, ctx.dt_s, starts, ends, y)
            out[self.channel] = y
            return out
        return payload


AUGMENTATION = SensorLag
