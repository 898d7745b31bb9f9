"""Every chamber and lumped-loop hypothesis offers a bench check, the page's advice where a recording cannot tell
it from another; a check for one channel names that channel."""

from __future__ import annotations

import pytest

from verify.diagnose.base import augmentation_classes
from verify.diagnose.nominal.chamber import Chamber
from verify.diagnose.nominal.windkessel import Windkessel2


@pytest.mark.parametrize("nominal", [Chamber(), Windkessel2()], ids=["chamber", "windkessel2"])
def test_every_hypothesis_states_a_bench_check_for_its_own_channel(nominal):
    hyps = [a for cls in augmentation_classes() for a in cls.variants(nominal)]
    assert len(hyps) >= (15 if nominal.name == "chamber" else 5)
    for a in hyps:
        text = a.bench_check_text()
        assert len(text) > 40 and "{" not in text, a.key
        if a.channel:
            assert a.channel in text, a.key
    # the laser's gain is checked with injected volumes, the transducers' against a reference
    if nominal.name == "chamber":
        by_key = {a.key: a.bench_check_text() for a in hyps}
        assert "compliance membrane --calibrate" in by_key["sensor_gain_offset[w_mm]"]
        assert "water column" in by_key["sensor_gain_offset[p_air_mmHg]"]
