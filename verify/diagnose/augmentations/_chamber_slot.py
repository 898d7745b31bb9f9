"""Shared base of the chamber families: an augmentation that writes one slot of the plant's `aug` vector.

The physics lives in ref/plant.py (the term that reads the slot); a chamber
family only names the slot, its parameter and bounds. Applies only to a
nominal with the `plant_aug` hook (the chamber). Not discovered by the engine
(leading underscore). Never: hold physics here.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from verify.diagnose.base import Augmentation, Param


class ChamberSlot(Augmentation):
    hooks = frozenset({"plant_aug"})
    slot: ClassVar[int]
    param: ClassVar[Param]

    def why_not(self, nominal):
        return f"{nominal.name} has no hook plant_aug (a chamber-plant family)" if not self.applies_to(nominal) else ""

    def parameters(self, nominal, data):
        return [self.param]

    def apply(self, hook, payload, p, ctx):
        if hook != "plant_aug":
            return payload
        out = np.array(payload, dtype=float)
        out[self.slot] += float(p[self.param.name])
        return out


class ChamberChannelSlot(Augmentation):
    """A measurement-side chamber family with one slot per measured channel (one hypothesis each)."""

    hooks = frozenset({"plant_aug"})
    slots: ClassVar[dict[str, int]]  # recording channel -> A_* slot
    channels_attr: ClassVar[str]  # the nominal's attribute listing the channels it offers

    @classmethod
    def variants(cls, nominal):
        if "plant_aug" not in nominal.hooks:
            return []
        return [cls(ch) for ch in getattr(nominal, cls.channels_attr, ()) if ch in cls.slots]

    def why_not(self, nominal):
        return f"{nominal.name} has no hook plant_aug (a chamber-plant family)" if "plant_aug" not in nominal.hooks \
            else f"{nominal.name} lists no channel in {self.channels_attr}"

    def channel_param(self) -> Param:
        raise NotImplementedError

    def parameters(self, nominal, data):
        return [self.channel_param()]

    def apply(self, hook, payload, p, ctx):
        if hook != "plant_aug":
            return payload
        out = np.array(payload, dtype=float)
        out[self.slots[self.channel]] += float(p[self.channel_param().name])
        return out
