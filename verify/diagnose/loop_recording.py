"""`LoopRecording`: one lumped-loop recording (central flow and pressures) in memory.

Holds arrays and where they came from; validation lives in the readers.
Never: read files or fit anything here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class LoopRecording:
    """A mock-loop recording on a uniform time grid.

    `q_in_mLs` is the central (aortic) inflow, `p_central_mmHg` the central
    pressure, `p_peripheral_mmHg` the peripheral (radial) pressure (may be
    all-NaN when a source does not have it).
    """

    t_s: np.ndarray
    q_in_mLs: np.ndarray
    p_central_mmHg: np.ndarray
    p_peripheral_mmHg: np.ndarray
    source: str = "<memory>"
    meta: dict = field(default_factory=dict)

    @property
    def fs_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t_s)))

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    def __len__(self) -> int:
        return int(self.t_s.size)

    def head(self, duration_s: float) -> "LoopRecording":
        """The samples in the first ``duration_s`` seconds (t - t0 < duration_s), as a new recording whose
        `source` says it is an excerpt."""
        # Half a step short of the end: on a float grid the sample at t0 + duration_s may land just below it.
        n = int(np.count_nonzero(self.t_s - self.t_s[0] < duration_s - 0.5 / self.fs_hz))
        return LoopRecording(t_s=self.t_s[:n].copy(), q_in_mLs=self.q_in_mLs[:n].copy(),
                             p_central_mmHg=self.p_central_mmHg[:n].copy(),
                             p_peripheral_mmHg=self.p_peripheral_mmHg[:n].copy(),
                             source=f"{self.source} (first {duration_s:g} s)",
                             meta=dict(self.meta, excerpt_s=duration_s))
