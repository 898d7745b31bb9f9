"""The logged valve command as evidence on when the logger read ``w`` and ``p_fluid`` (channel_skew or not).

Used by the chamber nominal (``Chamber.side_evidence``); the leading underscore keeps it out of the
nominal registry.

The controller computes each tick's command from its own samples of ``p_fluid``
and ``w`` at the tick; the logger records the same sensors and the command in
effect. Under a sensor lag or a gain error the controller saw what was logged
(the fault is in the sensor). Under a channel skew only the logger reads the
channel ``s`` late, so the controller saw ``x_log(t - s)``. The chamber fit
cannot tell the two apart on the logged channels (a lag of tau and a skew of
-tau predict the same record to first order); the command can.

The check: replay the controller's PI from the logged channels, once with the
base hypothesis's skews and once with the candidate's; their difference is the
candidate's *command signature* ``d``. The logged command's share of it,
``beta`` (least squares of ``u_logged - u_replayed(base)`` on ``d``, over the
ticks a logger sample nearly coincides with; the integrator's unknown state
absorbed per 1 s block by a constant and a slope), is 1 if the candidate is
right and 0 if the base is. ``delta_chi2 = ((beta - 1)^2 - beta^2) / se^2``
compares the two: below ``-DECISIVE`` the command supports the candidate, above
``+DECISIVE`` it contradicts it.

CHOICE: the replay is the float reference controller's PI of bench.md (gains,
centre, set-point clamp, membrane volume polynomial). The bench's integer
firmware also quantises what it reads and writes; that adds noise-like error to
the residual, not to the signature. Ticks near the command's clamps or the
air-pressure vent limit are left out (the PI's anti-windup and vent modes).
Never: fit anything, or know a family by name (it reads skews, not hypotheses).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Mapping, Sequence

import numpy as np
from scipy.signal import savgol_filter

from ref.bench_params import BENCH, Bench
from ref.membrane import volume_coordinate_mL

DECISIVE = 10.0  # as the engine's BIC_DECISIVE: 2 ln(Bayes factor) above 10 is very strong evidence
BLOCK_S = 1.0  # nuisance block: the integrator's state at its start and a drift are a constant and a slope
CLAMP_MARGIN_mV = 100.0  # ticks whose logged command is this close to 0 or the DAC top are left out
VENT_MARGIN_mmHg = 10.0  # ticks whose logged air pressure is this close to the vent limit are left out
MIN_TICKS = 200
SG_WINDOW = 9  # logger samples (17.6 ms) of the smoothing the signature is computed from
# CHOICE: ticks whose first logger sample falls within 0.2 ms of the tick (a tenth of them: the 512 Hz logger
# drifts across the 500 Hz ticks every 83 ms); 0.1 ms halves the ticks for no less bias (same records)
COINCIDE_S = 0.2e-3


@dataclass(frozen=True)
class CommandCheck:
    """The logged command's verdict between two hypotheses' skews (``beta`` 1: the candidate's; 0: the base's).

    ``skew_p_fluid_s`` and ``skew_w_s`` are the candidate's."""

    beta: float
    se: float
    delta_chi2: float
    verdict: str  # "supported", "contradicted" or "undecided"
    n_ticks: int
    signature_rms_mV: float
    skew_p_fluid_s: float
    skew_w_s: float
    what: str = ("the logged valve command against the controller replayed from the logged w and p_fluid, "
                 "with the base's and with the candidate's channel skews")

    def as_dict(self) -> dict:
        return asdict(self)


def skew_check(raw: Mapping[str, np.ndarray], tick_phase_s: float, base_skews_s: tuple[float, float],
               cand_skews_s: tuple[float, float], spans_s: Sequence[tuple[float, float]],
               bench: Bench = BENCH) -> CommandCheck | None:
    """The command's verdict between two hypotheses' skews ``(p_fluid, w)`` (seconds late), on the ticks in
    ``spans_s``: ``beta`` 1 when the controller saw what the candidate says, 0 when it saw what the base says.

    ``raw``: the recording's own columns at the logger rate: ``t_s``, ``u_valve_mV``, ``w_mm``,
    ``p_fluid_mmHg``, ``p_air_mmHg``, ``slope_mL_per_mmHg``, ``intercept_mL``. None when the two skews are
    the same (nothing to tell apart; with a base of no skew: the candidate says the controller saw the logged
    signal) or too few ticks remain.
    """
    if tuple(base_skews_s) == tuple(cand_skews_s):
        return None
    ctl = bench.controller
    ts = ctl.ts_s
    t = raw["t_s"]
    u_max = (bench.converters.dac_codes - 1) * bench.converters.dac_mV_per_code
    tm_parts = []
    for a, b in spans_s:
        m0, m1 = int(np.ceil((a - tick_phase_s) / ts)), int(np.floor((b - tick_phase_s) / ts)) - 1
        if m1 > m0:
            tm_parts.append(tick_phase_s + np.arange(m0, m1) * ts)
    if not tm_parts:
        return None
    tm = np.concatenate(tm_parts)
    # the command of tick m is in effect from the tick on: the first logger sample inside the tick reads it
    j = np.searchsorted(t, tm)
    ok = j < t.size
    ok[ok] &= t[j[ok]] < tm[ok] + ts
    tm, j = tm[ok], j[ok]
    u_log = raw["u_valve_mV"][j]
    slope, icpt = raw["slope_mL_per_mmHg"][j], raw["intercept_mL"][j]
    smooth = {c: savgol_filter(raw[c], SG_WINDOW, 3) for c in ("p_fluid_mmHg", "w_mm")}

    def error_mL(tq: np.ndarray, dt_pf: float, dt_w: float, src: Mapping[str, np.ndarray]) -> np.ndarray:
        pf = np.interp(tq - dt_pf, t, src["p_fluid_mmHg"])
        w = np.interp(tq - dt_w, t, src["w_mm"])
        v_set = np.clip(icpt + slope * pf, ctl.v_set_min_mL, ctl.v_set_max_mL)
        return v_set - volume_coordinate_mL(w, bench.membrane)

    # What the controller saw if the base is right, at the ticks a logger sample (nearly) coincides with:
    # there the sample reads the controller's own value, noise included (one noise process, ref.noise).
    # Between samples an interpolated value misses both the band-limited noise and the fine structure the
    # valve's tick-by-tick command puts on p_fluid (through P_a), and the share came out biased by up to
    # 0.16 ms of apparent p_fluid skew on records without any (verify.synth none seeds 8, 21).
    e_base = error_mL(t[j], *base_skews_s, raw)
    e_int = error_mL(tm, *base_skews_s, raw)  # every tick's error, for the integrator (its noise averages out)
    # CHOICE: the signature from the logged channels smoothed (Savitzky-Golay, 9 samples, cubic: it keeps the
    # beat's slopes, which the signature is), so that it carries none of the noise the residual carries
    e_sig = error_mL(tm, *cand_skews_s, smooth) - error_mL(tm, *base_skews_s, smooth)
    keep = ((u_log > CLAMP_MARGIN_mV) & (u_log < u_max - CLAMP_MARGIN_mV) & (t[j] - tm < COINCIDE_S)
            & (raw["p_air_mmHg"][j] < ctl.p_air_limit_mmHg - VENT_MARGIN_mmHg))
    block = np.floor((tm - tm[0]) / BLOCK_S).astype(np.int64)
    # per block: the PI on each error (integral from the block's start; its state there is a nuisance)
    ki_ts = ctl.ki_mV_per_mL_s * ts
    ys, ds, sb, db = [], [], [], []
    for k in np.unique(block[keep]):
        sel = np.flatnonzero((block == k) & keep)
        if sel.size < 4:
            continue
        blk = np.flatnonzero(block == k)
        pos = np.searchsorted(blk, sel)
        i_base = ki_ts * np.cumsum(e_int[blk])[pos]
        i_sig = ki_ts * np.cumsum(e_sig[blk])[pos]
        y = u_log[sel] - (ctl.valve_centre_mV + ctl.kp_mV_per_mL * e_base[sel] + i_base)
        d = ctl.kp_mV_per_mL * e_sig[sel] + i_sig
        a = np.column_stack([np.ones(sel.size), tm[sel] - tm[sel].mean()])
        q, _ = np.linalg.qr(a)
        y = y - q @ (q.T @ y)
        d = d - q @ (q.T @ d)
        ys.append(y)
        ds.append(d)
        sb.append(float(d @ y))
        db.append(float(d @ d))
    n = int(sum(y.size for y in ys))
    dd = float(np.sum(db))
    if n < MIN_TICKS or dd <= 0.0:
        return None
    beta = float(np.sum(sb)) / dd
    # CHOICE: the standard error from the blocks' own scores (robust to the residual's correlation inside
    # a block, which the command noise has: the sensor noise is band-limited and the PI integrates it)
    se = float(np.sqrt(np.sum((np.array(sb) - beta * np.array(db)) ** 2)) / dd)
    se = max(se, 1e-12)
    dchi2 = ((beta - 1.0) ** 2 - beta ** 2) / se ** 2
    verdict = "supported" if dchi2 < -DECISIVE else "contradicted" if dchi2 > DECISIVE else "undecided"
    return CommandCheck(beta=beta, se=se, delta_chi2=float(dchi2), verdict=verdict, n_ticks=n,
                        signature_rms_mV=float(np.sqrt(np.mean(np.concatenate(ds) ** 2))),
                        skew_p_fluid_s=float(cand_skews_s[0]), skew_w_s=float(cand_skews_s[1]))
