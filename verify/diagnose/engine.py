"""The generic diagnosis: calibrate a nominal model, locate its residual, name and model the effect.

Composes a `NominalModel` with the `Augmentation` families that apply to it:
least-squares calibration on the training beats, held-out comparison on the
later beats (phase-binned, beat-averaged residuals so noise averages out), a
naming threshold calibrated on recordings without any effect, a forward search
when more than one family is significant, and `unexplained` when structure is
left. Never: know a nominal or a family by name, read files, or draw figures.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares

from verify.diagnose import signals
from verify.diagnose.base import (EFFECT_NAMES, VERDICT_NONE, VERDICT_UNEXPLAINED, Augmentation, Diagnosis,
                                  NominalModel, Param, Prepared, augmentation_classes)
from verify.diagnose.limits import family_bounds
from verify.diagnose.locate import NBINS, locate_channel

# CHOICE: the first 60 % of the complete beats train, the rest is held out untouched.
TRAIN_FRACTION = 0.6
MAX_FAMILIES = 3          # forward-search depth
ALIAS_FLOORS = 0.2        # hypotheses closer than this many beat-average noise floors are tied
BIC_DECISIVE = 10.0       # a BIC this much higher is 'very strong' evidence against (Kass and Raftery 1995)
RAW_WORSE_Z = 2.0         # the raw held-out test fails a candidate worse by more than this many standard errors
RAW_EVIDENCE_Z = 1.96     # the raw-evidence route's lower bound on the raw held-out improvement (two-sided 95 %)
MAX_NFEV = 80             # least-squares iterations per fit (a good start is always given)
# candidate fits run concurrently on this many threads: the machine's cores unless
# COMPLIANCE_DIAG_THREADS (a positive integer; 1 = serial) says otherwise
FIT_THREADS: int | None = None


def fit_threads() -> int:
    """FIT_THREADS if set, else COMPLIANCE_DIAG_THREADS, else the core count (KitError on a bad value)."""
    if FIT_THREADS is not None:
        return max(1, int(FIT_THREADS))
    env = os.environ.get("COMPLIANCE_DIAG_THREADS", "").strip()
    if not env:
        return os.cpu_count() or 1
    if not env.isdigit() or int(env) < 1:
        from ref.errors import KitError

        raise KitError("must be a positive integer", field="COMPLIANCE_DIAG_THREADS", value=env)
    return int(env)
# Fallbacks when a nominal has no calibrated threshold file (stated in the output).
DEFAULT_THRESHOLD = {"heldout_improvement": 0.10, "unexplained_chi2": 4.0}
THRESHOLD_DIR = Path(__file__).parent / "thresholds"


@dataclass
class Fit:
    augs: list[Augmentation]
    names: list[str]
    params: list[Param]
    theta: dict
    sigma: dict
    pred: dict
    resid: dict
    cost: float
    n_res: int
    nfev: int
    metrics: dict = field(default_factory=dict)
    cov: np.ndarray | None = None  # parameter covariance (theta units, order of ``names``), inflated as sigma

    @property
    def k(self) -> int:
        return len(self.names)

    @property
    def keys(self) -> list[str]:
        return [a.key for a in self.augs]


class Engine:
    """One diagnosis of one prepared recording with one nominal model."""

    def __init__(self, nominal: NominalModel, data: Prepared, *, families: Sequence[type[Augmentation]] | None = None,
                 threshold: dict | None = None, train_fraction: float = TRAIN_FRACTION) -> None:
        self.nominal = nominal
        self.data = data
        classes = list(families) if families is not None else augmentation_classes()
        self.candidates: list[Augmentation] = []
        self.not_applicable: list[dict] = []
        for cls in classes:
            variants = cls.variants(nominal)
            if variants:
                self.candidates.extend(variants)
            else:
                self.not_applicable.append({"family": cls.name, "reason": cls().why_not(nominal)})
        # A family may have one implementation per kind of nominal (a lumped-loop one and a chamber one):
        # it is "not applicable" only when none of its implementations applies.
        have = {a.name for a in self.candidates}
        merged: dict[str, list[str]] = {}
        for n in self.not_applicable:
            if n["family"] not in have and n["reason"] not in merged.setdefault(n["family"], []):
                merged[n["family"]].append(n["reason"])
        self.not_applicable = [{"family": f, "reason": "; ".join(r)} for f, r in merged.items()]
        self.threshold = threshold if threshold is not None else load_threshold(nominal)
        nb = len(data.beat_starts) - 1
        n_train = max(3, int(round(train_fraction * nb)))
        self.beats_train = np.arange(0, n_train)
        self.beats_held = np.arange(n_train, nb)
        self.beats_all = np.arange(nb)
        self.win_train = nominal.windows(data, self.beats_train)
        self.win_held = nominal.windows(data, self.beats_held)
        self.win_all = self.win_train + self.win_held
        self.train_mask = _mask(data.n, self.win_train)
        self.held_mask = _mask(data.n, self.win_held)
        self.train_idx = np.flatnonzero(self.train_mask)
        self.beat, self.phase = signals.phase_of(data.n, data.beat_starts)
        self.nominal_params = nominal.parameters(data)
        self.scale = {ch: max(data.noise_sd.get(ch) or 0.0, 1e-6) for ch in nominal.outputs}
        self.norm: dict[str, float] = {}
        self.n_eff_factor = 1.0

    # ---------------------------------------------------------------- fitting
    def fit(self, augs: Sequence[Augmentation], start: dict | None = None) -> Fit:
        """Least squares on the training windows; nominal and augmentation parameters together."""
        augs = list(augs)
        params: list[Param] = list(self.nominal_params)
        names = [p.name for p in params]
        for a in augs:
            for p in a.parameters(self.nominal, self.data):
                params.append(p)
                names.append(f"{a.key}.{p.name}")
        start = dict(start or {})
        x0 = np.array([np.clip(start.get(n, p.clipped_init()), p.lower, p.upper) / p.scale
                       for n, p in zip(names, params)])
        lo = np.array([p.lower / p.scale for p in params])
        hi = np.array([p.upper / p.scale for p in params])
        x0 = np.clip(x0, lo + 1e-12 * (hi - lo), hi - 1e-12 * (hi - lo))
        outs = self.nominal.outputs
        meas = {ch: self.data.outputs[ch][self.train_idx] for ch in outs}

        def fun(x):
            theta = {n: float(v * p.scale) for n, v, p in zip(names, x, params)}
            pred = self.predict(theta, augs, self.win_train)
            res = [(pred[ch][self.train_idx] - meas[ch]) / self.scale[ch] for ch in outs]
            r = np.concatenate(res)
            return np.where(np.isfinite(r), r, 1e3)

        best = None
        n_new = len(augs[-1].parameters(self.nominal, self.data)) if augs else 0
        for x_try in _starts(x0, lo, hi, x0.size - n_new):
            sol = least_squares(fun, x_try, bounds=(lo, hi), method="trf", x_scale="jac",
                                max_nfev=getattr(self.nominal, "max_nfev", MAX_NFEV),
                                xtol=1e-9, ftol=1e-9)
            if best is None or sol.cost < best.cost:
                best = sol
        sol = best
        theta = {n: float(v * p.scale) for n, v, p in zip(names, sol.x, params)}
        pred = self.predict(theta, augs, self.win_all)
        resid = {ch: pred[ch] - self.data.outputs[ch] for ch in outs}
        # Parameter uncertainty from the Jacobian, inflated by the residual's correlation time
        # (correlated samples carry less information than their count says).
        m, k = sol.fun.size, sol.x.size
        s2 = 2.0 * sol.cost / max(m - k, 1)
        tau = self._corr_time(resid)
        scales = np.array([p.scale for p in params])
        try:
            cov = np.linalg.pinv(sol.jac.T @ sol.jac) * s2 * tau
            sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
            cov_theta = cov * np.outer(scales, scales)
        except np.linalg.LinAlgError:
            sd = np.full(k, np.nan)
            cov_theta = None
        sigma = {n: float(s * p.scale) for n, s, p in zip(names, sd, params)}
        f = Fit(augs=augs, names=names, params=params, theta=theta, sigma=sigma, pred=pred, resid=resid,
                cost=float(sol.cost), n_res=m, nfev=int(sol.nfev), cov=cov_theta)
        f.metrics = self.metrics(f)
        return f

    def evaluate(self, theta: dict, augs: Sequence[Augmentation], like: Fit | None = None) -> Fit:
        """A Fit at fixed parameters (nothing fitted), with the parameter list of ``like`` if given:
        a truth or a hand-set hypothesis scored exactly as a fit is."""
        augs = list(augs)
        pred = self.predict(theta, augs, self.win_all)
        resid = {ch: pred[ch] - self.data.outputs[ch] for ch in self.nominal.outputs}
        f = Fit(augs=augs, names=list(like.names) if like else [], params=list(like.params) if like else [],
                theta=dict(theta), sigma={}, pred=pred, resid=resid, cost=like.cost if like else 1.0,
                n_res=like.n_res if like else 1, nfev=0, cov=like.cov if like else None)
        f.metrics = self.metrics(f)
        return f

    def _raw_per_beat(self, f: Fit) -> np.ndarray:
        """Each held-out beat's share of ``J_raw`` (the shares sum to it): per channel, the beat's sum of squared
        residuals over the channel's held-out count and its weight."""
        out = np.zeros(len(self.beats_held))
        beat = self.beat[self.held_mask] - (self.beats_held[0] if len(self.beats_held) else 0)
        for ch, r in f.resid.items():
            x = r[self.held_mask]
            ok = np.isfinite(x) & (beat >= 0)
            if ok.any():
                ss = np.bincount(beat[ok], x[ok] ** 2, minlength=out.size)[:out.size]
                out += ss / (ok.sum() * self.norm[ch] ** 2)
        return out

    def _corr_time(self, f) -> float:
        """Samples per independent sample of the training residual (the worst output channel)."""
        resid = f.resid if isinstance(f, Fit) else f
        return max(signals.integrated_corr_time(resid[ch][self.train_mask], int(0.3 * self.data.fs_hz))
                   for ch in self.nominal.outputs)

    def predict(self, theta: dict, augs: Sequence[Augmentation], windows) -> dict[str, np.ndarray]:
        """The nominal's windowed prediction with each window's start state refined.

        The measured state at a window start carries noise and bias (the state is
        not measured without error); one Gauss-Newton step per window and state
        (exact for a linear model) removes both, so parameters are judged on the
        response inside the window, as multiple shooting does.
        """
        nom = self.nominal
        pred = nom.predict(theta, self.data, augs, windows)
        nw = len(windows)
        if nom.n_states == 0 or nw == 0:
            return pred
        wid = np.full(self.data.n, -1)
        for k, (a, b) in enumerate(windows):
            wid[a:b] = k
        sel = wid >= 0
        outs = nom.outputs
        r = {ch: np.where(sel, self.data.outputs[ch] - pred[ch], 0.0) for ch in outs}
        sens = []
        for j in range(nom.n_states):
            off = np.zeros((nw, nom.n_states))
            off[:, j] = 1.0
            p2 = nom.predict(theta, self.data, augs, windows, x0_offset=off)
            sens.append({ch: np.where(sel, p2[ch] - pred[ch], 0.0) for ch in outs})
        ns = nom.n_states
        A = np.zeros((nw, ns, ns))
        g = np.zeros((nw, ns))
        for ch in outs:
            w2 = 1.0 / self.scale[ch] ** 2
            for i in range(ns):
                g[:, i] += w2 * np.bincount(wid[sel], sens[i][ch][sel] * r[ch][sel], minlength=nw)
                for j in range(i, ns):
                    v = w2 * np.bincount(wid[sel], sens[i][ch][sel] * sens[j][ch][sel], minlength=nw)
                    A[:, i, j] += v
                    if j != i:
                        A[:, j, i] += v
        A += 1e-12 * np.eye(ns)
        delta = np.linalg.solve(A, g[..., None])[..., 0]
        out = {}
        for ch in outs:
            corr = np.zeros(self.data.n)
            for i in range(ns):
                corr[sel] += delta[wid[sel], i] * sens[i][ch][sel]
            out[ch] = pred[ch] + corr
        for ch in pred:
            out.setdefault(ch, pred[ch])
        return out

    def metrics(self, f: Fit) -> dict:
        """Raw rms per channel and part, and the held-out beat-averaged (phase-binned) error."""
        out = {"train_rms": {}, "heldout_rms": {}, "heldout_struct_rms": {}, "chi2_heldout": {}}
        means, ses = {}, {}
        for ch, r in f.resid.items():
            out["train_rms"][ch] = float(np.sqrt(np.nanmean(r[self.train_mask] ** 2)))
            out["heldout_rms"][ch] = float(np.sqrt(np.nanmean(r[self.held_mask] ** 2)))
            m, se, _ = signals.phase_binned(r, self.beat, self.phase, self.beats_held, NBINS)
            means[ch], ses[ch] = m, se
            out["heldout_struct_rms"][ch] = float(np.sqrt(np.nanmean(m ** 2)))
            out.setdefault("heldout_floor_ms", {})[ch] = float(np.nanmean(se ** 2))  # noise floor of the average
            with np.errstate(invalid="ignore", divide="ignore"):
                out["chi2_heldout"][ch] = float(np.nanmean((m / se) ** 2))
        if not self.norm:  # the first fit (the nominal) fixes each channel's weight
            self.norm = {ch: max(out["heldout_rms"][ch], 1e-12) for ch in f.resid}
        out["J_struct"] = float(sum((out["heldout_struct_rms"][ch] / self.norm[ch]) ** 2 for ch in f.resid))
        # every channel's beat-averaged residual in one vector, weighted so its squared norm is J_struct
        # (NaN where a phase bin holds no sample), and the bins' standard errors (profiling works on these)
        out["heldout_binned"] = np.concatenate([means[ch] / self.norm[ch] / np.sqrt(NBINS) for ch in f.resid])
        out["heldout_binned_se"] = np.concatenate([ses[ch] for ch in f.resid])
        out["J_floor"] = float(sum(out["heldout_floor_ms"][ch] / self.norm[ch] ** 2 for ch in f.resid))
        out["J_raw"] = float(sum((out["heldout_rms"][ch] / self.norm[ch]) ** 2 for ch in f.resid))
        out["J_raw_per_beat"] = self._raw_per_beat(f)
        mse_train = 2.0 * f.cost / max(f.n_res, 1)
        n_eff = f.n_res / self.n_eff_factor
        out["aic"] = float(n_eff * np.log(mse_train) + 2 * len(f.names))
        out["bic"] = float(n_eff * np.log(mse_train) + len(f.names) * np.log(n_eff))
        return out

    def profile_basis(self, f: Fit) -> Profile:
        """How the held-out beat-averaged residual moves with each of the fit's parameters: one column
        per parameter (finite differences of the replay at the fit, each column of unit norm), and the
        training's own uncertainty of those parameters as a prior on the columns' coefficients.

        Nothing is fitted on the held-out beats: the columns come from the model alone, and
        ``compare`` only discounts the part of a residual a change of the parameters *as large as the
        training allows* explains (a ridge, ``Profile.outside``).
        """
        v0 = f.metrics["heldout_binned"]
        cols, moves, idx = [], [], []
        for i, (name, p) in enumerate(zip(f.names, f.params)):
            theta = dict(f.theta)
            step = max(1e-3 * abs(theta[name]), 1e-3 * p.scale)
            theta[name] = theta[name] + step if theta[name] + step <= p.upper else theta[name] - step
            col = self.evaluate(theta, f.augs).metrics["heldout_binned"] - v0
            norm = np.sqrt(np.nansum(col ** 2))
            if norm > 0:
                cols.append(col / norm)
                moves.append((theta[name] - f.theta[name]) / norm)  # parameter change per unit coefficient
                idx.append(i)
        a = np.array(cols).T if cols else np.zeros((v0.size, 0))
        prec = None
        if idx and f.cov is not None and np.all(np.isfinite(f.cov)):
            d = np.array(moves)
            cov_c = f.cov[np.ix_(idx, idx)] / np.outer(d, d)  # covariance of the coefficients
            prec = np.linalg.pinv(cov_c, rcond=1e-12, hermitian=True)
        return Profile(a, prec)

    # ---------------------------------------------------------------- comparison
    def compare(self, base: Fit, cand: Fit, basis: Profile | None = None, step: int = 1) -> dict:
        """A candidate against the base on the held-out beats; ``basis`` (``profile_basis(base)``) profiles;
        ``step``: the forward search's step the candidate would be named at (its thresholds, ``thresholds_at``)."""
        mb, mc = base.metrics, cand.metrics
        # Fraction of the base's beat-averaged residual power removed; power below the noise floor of a
        # beat average (its squared standard error) is not structure, so the floor bounds the denominator.
        denom = max(mb["J_struct"], mb["J_floor"])
        imp = (mb["J_struct"] - mc["J_struct"]) / denom if denom > 0 else 0.0
        out = {"heldout_improvement_unprofiled": float(imp)}
        if basis is not None:
            # Profiled: only the held-out structure no change of the base's own parameters that the training
            # allows could explain counts, for base and candidate alike (a calibration error is not an effect).
            vb, vc = mb["heldout_binned"], mc["heldout_binned"]
            sc = self._z_scale(base)
            ok = np.isfinite(vb) & np.isfinite(vc) & np.isfinite(sc) & np.all(np.isfinite(basis.a), axis=1)
            xb, xc = basis.outside(vb, ok, sc), basis.outside(vc, ok, sc)
            jb, jc = float(xb @ xb), float(xc @ xc)
            imp = (jb - jc) / max(jb, mb["J_floor"]) if max(jb, mb["J_floor"]) > 0 else 0.0
            out["J_profiled"] = jc
        imp_raw = 1.0 - mc["J_raw"] / mb["J_raw"] if mb["J_raw"] > 0 else 0.0
        # its standard error from the held-out beats' paired shares (the beats are the independent units)
        share = (mb["J_raw_per_beat"] - mc["J_raw_per_beat"]) / mb["J_raw"] if mb["J_raw"] > 0 else np.zeros(1)
        raw_se = float(np.std(share, ddof=1) * np.sqrt(share.size)) if share.size > 1 else 0.0
        d_bic = mc["bic"] - mb["bic"]
        out.update({"heldout_improvement": float(imp), "heldout_improvement_raw": float(imp_raw),
                    "heldout_improvement_raw_se": raw_se, "step": int(step),
                    "delta_aic": float(mc["aic"] - mb["aic"]), "delta_bic": float(d_bic)})
        self._judge(out)
        return out

    def thresholds_at(self, step: int) -> tuple[float, float]:
        """The gated and the held-out-alone threshold of forward-search step ``step`` (1: the first name).

        CHOICE (session 19): a later step has its own pair (``heldout_improvement_later``,
        ``heldout_improvement_alone_later``), calibrated on records with exactly one effect, named at the first
        step, on which any second name is false (``calibrate_chamber --later``). The first step's are calibrated
        on records without an effect, and a later step's base has already taken the effect's structure out:
        what is left is smaller, so the same fraction of it is less (series_resistance 2903 got a false second
        name, a gain on w, at 30.6 % against the alone threshold's 29.9 %, BIC +8.6). A threshold file without
        them (the Windkessel's) keeps the first step's at every step; an absent held-out-alone one shuts that
        test (infinite)."""
        t = self.threshold
        gated = float(t["heldout_improvement"])
        alone = float(t.get("heldout_improvement_alone", np.inf))
        if step > 1:
            gated = float(t.get("heldout_improvement_later", gated))
            alone = float(t.get("heldout_improvement_alone_later", alone))
        return gated, alone

    def raw_evidence_at(self, step: int) -> float:
        """The raw-evidence route's threshold (``passes_raw_evidence``) at forward-search step ``step``.

        CHOICE (session 22): the first step only. It is calibrated on records without an effect (their whole
        first-step rankings, ``calibrate_chamber --raw-evidence``); a later step's false names have no such
        calibration, and a BIC-supported false later name is already the later steps' known weakness (31701,
        70019). A threshold file without ``raw_evidence_lower_bound`` (the Windkessel's) shuts it (infinite)."""
        return float(self.threshold.get("raw_evidence_lower_bound", np.inf)) if step == 1 else np.inf

    def _judge(self, cmp: dict) -> None:
        """A comparison's ``significant`` (the naming tests at its step's thresholds, its side evidence's verdict
        included: ``naming_route``), and which test named it where that is not the gated one:
        ``named_on_heldout_alone`` (``passes_alone``: the BIC does not support it) or ``named_on_raw_evidence``
        (``passes_raw_evidence``: only the raw held-out error does); and ``vetoed_by_raw_test`` where only the
        gated test's raw condition stopped it (reported, session 24)."""
        for k in ("named_on_heldout_alone", "named_on_raw_evidence", "vetoed_by_raw_test"):
            cmp.pop(k, None)
        gated, alone = self.thresholds_at(cmp["step"])
        verdict = (cmp.get("side_evidence") or {}).get("verdict")
        route = naming_route(cmp["heldout_improvement"], cmp["heldout_improvement_raw"], cmp["delta_bic"], gated,
                             verdict, cmp["heldout_improvement_raw_se"], alone, self.raw_evidence_at(cmp["step"]))
        cmp["significant"] = route is not None
        if route == "alone":
            cmp["named_on_heldout_alone"] = True
        elif route == "raw_evidence":
            cmp["named_on_raw_evidence"] = True
        elif route is None and only_raw_test_fails(cmp["heldout_improvement"], cmp["heldout_improvement_raw"],
                                                   cmp["delta_bic"], gated, verdict, cmp["heldout_improvement_raw_se"]):
            cmp["vetoed_by_raw_test"] = True

    def _side_evidence(self, base: Fit, cand: Fit, cmp: dict) -> None:
        """Add the nominal's independent evidence (``side_evidence``: candidate against base, on the held-out
        windows) to a comparison whose candidate lowers the BIC, and let it decide what the raw held-out test
        cannot.

        CHOICE: a hypothesis the evidence decisively contradicts is not named (it stays in the ranking,
        marked). One it decisively supports needs the threshold and the BIC but not a lower raw held-out
        error: that test is a coin toss when the hypothesis's held-out signal is a small fraction of the
        noise (a 0.3 ms skew of w: -0.13 % on benchmark record channel_skew 7100), and the evidence is a
        sharper held-out test of the same hypothesis. Among tied hypotheses a supported one is named (run).
        """
        if not cmp["delta_bic"] < 0.0:
            return
        ev = self.nominal.side_evidence(self.data, self.win_held, (base.theta, base.augs), (cand.theta, cand.augs))
        if ev is None:
            return
        cmp["side_evidence"] = ev
        self._judge(cmp)
        raw, raw_se = cmp["heldout_improvement_raw"], cmp["heldout_improvement_raw_se"]
        if cmp["significant"] and not passes_raw_test(raw, raw_se):
            cmp["raw_test_waived"] = True

    def run(self) -> Diagnosis:
        t0 = time.perf_counter()
        base = self.fit([])
        self.n_eff_factor = self._corr_time(base)
        base.metrics = self.metrics(base)
        nominal_fit = base
        current = base
        named: list[Augmentation] = []
        steps: list[dict] = []
        ranking: list[dict] = []
        aliases: list[dict] = []
        remaining = list(self.candidates)
        bounds: dict[str, dict] = {}  # each hypothesis's effect bounds, from the last step that fitted it
        dropped_keys: set[str] = set()  # the named hypotheses and those tied with them: no bound stated
        basis, basis_fit = None, None  # the last step's profile basis and the fit it was taken at
        while remaining and len(named) < MAX_FAMILIES:
            # every candidate's fit is independent of the others: fitted concurrently (the
            # replays and the linear algebra release the GIL), collected in candidate order
            fits = self._map(lambda a: self.fit(named + [a], start=current.theta), remaining)
            basis = self.profile_basis(current) if self.nominal.profile_heldout else None
            basis_fit = current
            rows = [(a, cand, self.compare(current, cand, basis, step=len(named) + 1))
                    for a, cand in zip(remaining, fits)]
            rows.sort(key=lambda r: -r[2]["heldout_improvement"])
            for _a, cand, cmp in rows:
                self._side_evidence(current, cand, cmp)
            groups = self._alias_groups(current, rows)
            step_rows = [_rank_row(a, c, cmp, current, groups) for a, c, cmp in rows]
            for a, c, _cmp in rows:
                bounds[a.key] = family_bounds(a.key, a.name, a.channel or "", len(named) + 1, c.names, c.params,
                                              c.theta, c.sigma, a.effect_parameters)
            if not named:
                ranking = step_rows
            sig = [r for r in rows if r[2]["significant"]]
            if not sig:
                steps.append({"step": len(named) + 1, "added": None, "ranking": step_rows})
                break
            best_a, best_fit, best_cmp = sig[0]
            group = groups.get(best_a.key, [best_a.key])
            by_key = {r[0].key: r for r in sig}
            tied = [k for k in group if k in by_key]  # a tie with a hypothesis that fails the tests is no tie
            if len(tied) > 1:
                pick, others, why = pick_among_tied(tied, {k: by_key[k][2] for k in tied})
                best_a, best_fit, best_cmp = by_key[pick]
                checks = {k: by_key[k][0].bench_check_text() for k in [pick] + others}
                aliases.append({"named": pick, "indistinguishable_from": others, "why": why,
                                "bench_checks": {k: v for k, v in checks.items() if v}})
            steps.append({"step": len(named) + 1, "added": best_a.key, "ranking": step_rows,
                          "heldout_improvement": best_cmp["heldout_improvement"]})
            named.append(best_a)
            current = best_fit
            drop = set(group)
            dropped_keys.update(drop)
            # CHOICE: later steps refit only the candidates that improved the held-out error at
            # this step (one that did not help alone is not tried again on top of another), which
            # halves a two-step search over fifteen families
            helped = {a.key for a, _c, cmp in rows if cmp["heldout_improvement"] > 0.0}
            remaining = [a for a in remaining if a.key not in drop and a.key in helped]

        final = current
        located_before = {ch: locate_channel(self.data, ch, nominal_fit.resid[ch], self.beats_all, self.beats_held,
                                             self.train_mask, self.held_mask) for ch in self.nominal.outputs}
        located_after = {ch: locate_channel(self.data, ch, final.resid[ch], self.beats_all, self.beats_held,
                                            self.train_mask, self.held_mask) for ch in self.nominal.outputs}
        # profiled like the naming test: structure a recalibration would remove is not unexplained
        # a search that stopped for want of a significant family already has the final fit's basis
        reuse = basis if basis_fit is final else None
        prof_chi2 = self.profiled_chi2(final, reuse) if self.nominal.profile_heldout else None
        unexplained = self._unexplained(final, located_after, prof_chi2)
        effects = list(dict.fromkeys(a.key.split("[")[0] for a in named))  # a family once, first place
        effect = effects[0] if effects else (VERDICT_UNEXPLAINED if unexplained else VERDICT_NONE)
        if unexplained:  # structure no family explains comes last, after the named families
            effects.append(VERDICT_UNEXPLAINED)
        fitj = {part: {} for part in ("train_before", "train_after", "heldout_before", "heldout_after")}
        for ch in self.nominal.outputs:
            fitj["train_before"][ch] = nominal_fit.metrics["train_rms"][ch]
            fitj["train_after"][ch] = final.metrics["train_rms"][ch]
            fitj["heldout_before"][ch] = nominal_fit.metrics["heldout_rms"][ch]
            fitj["heldout_after"][ch] = final.metrics["heldout_rms"][ch]
        fitj["heldout_rms_change_pct"] = {ch: 100.0 * (fitj["heldout_after"][ch] / fitj["heldout_before"][ch] - 1)
                                          for ch in self.nominal.outputs}
        fitj["heldout_beat_averaged_before"] = nominal_fit.metrics["heldout_struct_rms"]
        fitj["heldout_beat_averaged_after"] = final.metrics["heldout_struct_rms"]
        fitj["heldout_beat_averaged_change_pct"] = {
            ch: 100.0 * (final.metrics["heldout_struct_rms"][ch] / nominal_fit.metrics["heldout_struct_rms"][ch] - 1)
            for ch in self.nominal.outputs}
        fitj["heldout_chi2_per_bin_before"] = nominal_fit.metrics["chi2_heldout"]
        fitj["heldout_chi2_per_bin_after"] = final.metrics["chi2_heldout"]
        if prof_chi2 is not None:
            fitj["heldout_chi2_per_bin_after_profiled"] = prof_chi2
        fitj["units"] = {ch: self.nominal.units.get(ch, "") for ch in self.nominal.outputs}
        fitj["beats"] = {"train": len(self.beats_train), "heldout": len(self.beats_held)}
        params = _param_table(final, self.nominal_params)
        params_nominal = _param_table(nominal_fit, self.nominal_params)
        ranking_full = ranking + [{"family": n["family"], "variant": "", "applicable": False,
                                   "note": n["reason"]} for n in self.not_applicable]
        arrays = self._arrays(nominal_fit, final)
        diag = Diagnosis(
            source=self.data.source, nominal=self.nominal.name, effect=effect, effects=effects,
            parameters={"final": params, "nominal_only": params_nominal, "named_keys": [a.key for a in named]},
            located={"before": located_before, "after": located_after,
                     "split": {"train_beats": [0, int(self.beats_train[-1])],
                               "heldout_beats": [int(self.beats_held[0]), int(self.beats_held[-1])],
                               "heldout_starts_s": float(self.data.t_s[self.data.beat_starts[self.beats_held[0]]])}},
            fit=fitj, ranking=ranking_full, threshold=dict(self.threshold, profiled=self.nominal.profile_heldout),
            unexplained=unexplained, limits=[b for k, b in bounds.items() if k not in dropped_keys],
            aliases=aliases, steps=steps, timing_s=time.perf_counter() - t0, arrays=arrays)
        return diag

    # ---------------------------------------------------------------- helpers
    @staticmethod
    def _map(fn, items: list) -> list:
        """``[fn(x) for x in items]`` on ``fit_threads()`` threads (results in order; the same numbers as serially)."""
        n = min(len(items), fit_threads())
        if n <= 1:
            return [fn(x) for x in items]
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=n) as pool:
            return list(pool.map(fn, items))

    def _alias_groups(self, current: Fit, rows) -> dict[str, list[str]]:
        """Candidates the held-out beats cannot tell apart are one group.

        Two hypotheses are tied when their held-out beat-averaged errors (profiled, when
        the nominal profiles) differ by less than ALIAS_FLOORS noise floors of the beat
        average (with 50 phase bins, 0.2 floors is a chi-square difference of 10).
        """
        groups: dict[str, list[str]] = {a.key: [a.key] for a, _, _ in rows}
        for i, (a, fa, ca) in enumerate(rows):
            for b, fb, cb in rows[i + 1:]:
                if ca["heldout_improvement"] <= 1e-3 or cb["heldout_improvement"] <= 1e-3:  # both must help
                    continue
                floor = min(fa.metrics["J_floor"], fb.metrics["J_floor"])
                ja, jb = ca.get("J_profiled", fa.metrics["J_struct"]), cb.get("J_profiled", fb.metrics["J_struct"])
                if abs(ja - jb) < ALIAS_FLOORS * floor:
                    groups[a.key].append(b.key)
                    groups[b.key].append(a.key)
        return groups

    def profiled_chi2(self, f: Fit, basis: Profile | None = None) -> dict[str, float]:
        """Per channel, the held-out chi-square per phase bin of the part of the beat-averaged residual
        that no change of the fit's parameters the training allows explains (``profile_basis``), the channels
        whitened by their standard errors together. ``basis``: ``profile_basis(f)`` if already taken."""
        basis = self.profile_basis(f) if basis is None else basis
        sc = self._z_scale(f)
        z = f.metrics["heldout_binned"] * sc
        ok = np.isfinite(z) & np.isfinite(sc) & np.all(np.isfinite(basis.a), axis=1)
        r = np.full(z.size, np.nan)
        r[ok] = basis.outside(f.metrics["heldout_binned"], ok, sc) * sc[ok]
        with np.errstate(invalid="ignore"):
            return {ch: float(np.nanmean(r[k * NBINS:(k + 1) * NBINS] ** 2)) if np.any(ok[k * NBINS:(k + 1) * NBINS])
                    else float("nan") for k, ch in enumerate(f.resid)}

    def _z_scale(self, f: Fit) -> np.ndarray:
        """Per held-out bin, J-space (``heldout_binned``) -> z-space (mean / its standard error)."""
        reps = np.repeat([self.norm[ch] * np.sqrt(NBINS) for ch in f.resid], NBINS)
        with np.errstate(invalid="ignore", divide="ignore"):
            return reps / f.metrics["heldout_binned_se"]

    def _unexplained(self, final: Fit, located: dict, prof: dict | None) -> dict | None:
        """Channels whose held-out chi2 per bin (``prof``: profiled, when given) exceeds the threshold."""
        thr = self.threshold["unexplained_chi2"]
        out = {}
        for ch in self.nominal.outputs:
            chi2 = prof[ch] if prof is not None else final.metrics["chi2_heldout"][ch]
            if chi2 > thr:
                m, se, _ = signals.phase_binned(final.resid[ch], self.beat, self.phase, self.beats_held, NBINS)
                z = np.abs(m / np.where(se > 0, se, np.nan))
                runs = [(a / NBINS, b / NBINS) for a, b in signals.contiguous_runs(np.nan_to_num(z) > 3.0)]
                out[ch] = {"chi2_per_bin": chi2, "profiled": prof is not None, "threshold": thr,
                           "phase_intervals_z_gt_3": [[float(a), float(b)] for a, b in runs],
                           "words": located[ch]["words"]}
        return out or None

    def _arrays(self, before: Fit, after: Fit) -> dict:
        """Figure data per output channel: `arrays[channel]` (and `arrays['channels']` in order)."""
        out = {"channels": list(self.nominal.outputs)}
        for ch in self.nominal.outputs:
            out[ch] = self._channel_arrays(ch, before, after)
        return out

    def _channel_arrays(self, ch: str, before: Fit, after: Fit) -> dict:
        d = self.data
        u_name = self.nominal.inputs[0]  # the figure correlates with the first (driving) input
        u = d.inputs[u_name]
        arr = {"t_s": d.t_s, "channel": ch, "measured": d.outputs[ch], "pred_before": before.pred[ch],
               "pred_after": after.pred[ch], "r_before": before.resid[ch], "r_after": after.resid[ch],
               "held_mask": self.held_mask, "train_mask": self.train_mask, "fs_hz": d.fs_hz,
               "beat_starts": d.beat_starts}
        for tag, f in (("before", before), ("after", after)):
            m, se, _ = signals.phase_binned(f.resid[ch], self.beat, self.phase, self.beats_held, NBINS)
            arr[f"phase_mean_{tag}"], arr[f"phase_se_{tag}"] = m, se
            fr, pr = signals.welch_psd(f.resid[ch][self.held_mask], d.fs_hz)
            arr["psd_f"], arr[f"psd_{tag}"] = fr, pr
            x = f.resid[ch][self.held_mask]
            arr[f"acf_{tag}"] = signals.acf(x[np.isfinite(x)], int(0.3 * d.fs_hz))
            lags, c = signals.ccf(np.where(self.held_mask, f.resid[ch], np.nan),
                                  np.where(self.held_mask, u, np.nan), int(0.3 * d.fs_hz))
            arr["ccf_lags_s"], arr[f"ccf_{tag}"] = lags / d.fs_hz, c
        _, arr["psd_signal"] = signals.welch_psd(d.outputs[ch][self.held_mask], d.fs_hz)
        arr["acf_band"] = 1.96 / np.sqrt(int(np.isfinite(after.resid[ch][self.held_mask]).sum()))
        qm, _, _ = signals.phase_binned(u, self.beat, self.phase, self.beats_held, NBINS)
        arr["phase_input_mean"] = qm
        arr["input_name"] = u_name
        return arr


@dataclass
class Profile:
    """Columns ``a`` (held-out binned residual per unit coefficient) and ``prec``, the precision of the
    coefficients the training allows (None: no prior, a free projection)."""

    a: np.ndarray
    prec: np.ndarray | None = None

    def outside(self, x: np.ndarray, ok: np.ndarray, sc: np.ndarray) -> np.ndarray:
        """The part of ``x[ok]`` (J-space) that no coefficient change the training allows explains: ridge least
        squares in z-space (``sc``), min |sc (x - a c)|^2 + c' prec c, the residual returned in J-space.

        CHOICE (session 7): the prior is the training fit's own covariance (sigma as reported, inflated by the
        residual's correlation time). A free projection lets a held-out-only recalibration far outside what
        the training beats allow mimic an effect (valve_hysteresis 6100: a dead-band shift)."""
        a, xo = self.a[ok], x[ok]
        if not a.shape[1]:
            return xo
        b = a * sc[ok, None]
        if self.prec is None:  # the free projection, in z-space as the ridge
            return xo - a @ np.linalg.lstsq(b, xo * sc[ok], rcond=1e-8)[0]
        c = np.linalg.lstsq(b.T @ b + self.prec, b.T @ (xo * sc[ok]), rcond=1e-12)[0]
        return xo - a @ c


def pick_among_tied(tied: Sequence[str], cmp: Mapping[str, dict],
                    rule: str = "engine") -> tuple[str, list[str], str]:
    """The hypothesis named among ``tied`` (significant, held-out errors within ALIAS_FLOORS of each other; ``cmp``
    their comparisons, ``compare`` and ``_side_evidence``'s keys), the others in the rule's order, and why. Also what
    ``verify.benchmarks.chamber_tie_rules`` re-scores logged rankings with.

    The held-out beats cannot tell them apart; independent evidence can: only what it supports is named, the
    first in effects.md order. CHOICE (``rule="engine"``): otherwise the information criterion on the training
    beats decides where it is decisive (BIC more than BIC_DECISIVE above the lowest drops out), and of those
    left the first in effects.md order is named. ``rule="lowest_bic"`` (an experiment, not the engine's): the
    lowest BIC is named; it costs the lumped benchmark 0.80 -> 0.63 (docs/synth.md, session 13). All are
    reported as aliases either way."""
    def order(k: str) -> tuple[int, str]:
        return EFFECT_NAMES.index(k.split("[")[0]), k

    apart = f"held-out beat-averaged errors within {ALIAS_FLOORS} noise floors of each other"
    supported = [k for k in tied if (cmp[k].get("side_evidence") or {}).get("verdict") == "supported"]
    if supported:
        pick = min(supported, key=order)
        return pick, [k for k in tied if k != pick], (
            f"{apart}; named the one the independent evidence supports ({cmp[pick]['side_evidence'].get('what', '')})")
    cannot = f"{apart}: the held-out beats cannot tell them apart; named the "
    if rule == "lowest_bic":
        ranked = sorted(tied, key=lambda k: (cmp[k]["delta_bic"], order(k)))
        return ranked[0], ranked[1:], cannot + "lowest BIC on the training beats"
    if rule != "engine":
        raise ValueError(f"unknown tie rule {rule!r}")
    low = min(cmp[k]["delta_bic"] for k in tied)
    ranked = sorted(tied, key=lambda k: (cmp[k]["delta_bic"] > low + BIC_DECISIVE, order(k)))
    return ranked[0], ranked[1:], (cannot + f"first in effects.md order of those within {BIC_DECISIVE:g} of the "
                                   "lowest BIC on the training beats")


def passes_naming_tests(improvement: float, improvement_raw: float, delta_bic: float, threshold: float,
                        verdict: str | None = None, raw_se: float = 0.0,
                        threshold_alone: float = np.inf, threshold_raw_evidence: float = np.inf) -> bool:
    """The naming tests, in the one place they are written (``naming_route``, which ``Engine._judge`` applies to
    every comparison, and the thresholds' calibration, which asks with ``threshold=-inf`` what the other tests
    let through).

    A held-out improvement (profiled) above the threshold, a lower BIC, and a raw held-out error that is not
    worse (``passes_raw_test``); the nominal's independent evidence (``verdict``), where there is any, vetoes a
    ``contradicted`` hypothesis and stands in for the raw test when it ``supported`` it. Or, without the BIC,
    a held-out improvement above ``threshold_alone`` and a raw held-out error that is not worse (``passes_alone``).
    Or a raw held-out improvement whose lower bound is above ``threshold_raw_evidence``, with a positive
    held-out improvement (``passes_raw_evidence``).
    ``improvement`` and the thresholds in the same unit, as ``improvement_raw`` and ``raw_se``.
    """
    return naming_route(improvement, improvement_raw, delta_bic, threshold, verdict, raw_se, threshold_alone,
                        threshold_raw_evidence) is not None


def naming_route(improvement: float, improvement_raw: float, delta_bic: float, threshold: float,
                 verdict: str | None = None, raw_se: float = 0.0,
                 threshold_alone: float = np.inf, threshold_raw_evidence: float = np.inf) -> str | None:
    """Which of the naming tests (``passes_naming_tests``, the same arguments) a candidate passes first:
    ``"gated"`` (the threshold, the BIC and the raw test), ``"alone"`` (``passes_alone``), ``"raw_evidence"``
    (``passes_raw_evidence``), or None (not named); a ``contradicted`` verdict vetoes all three."""
    if verdict == "contradicted":
        return None
    if (improvement > threshold and delta_bic < 0.0
            and (passes_raw_test(improvement_raw, raw_se) or verdict == "supported")):
        return "gated"
    if passes_alone(improvement, improvement_raw, threshold_alone, raw_se):
        return "alone"
    if passes_raw_evidence(improvement, improvement_raw, threshold_raw_evidence, raw_se):
        return "raw_evidence"
    return None


def only_raw_test_fails(improvement: float, improvement_raw: float, delta_bic: float, threshold: float,
                        verdict: str | None = None, raw_se: float = 0.0) -> bool:
    """Whether, of the gated test (``naming_route``, the same arguments), the threshold and the BIC pass and only
    the raw condition (``passes_raw_test``) fails: what a ranking marks ``vetoed_by_raw_test`` where no other
    route named the candidate, and what ``verify.benchmarks.chamber_raw_test`` re-scores."""
    return (verdict not in ("contradicted", "supported") and improvement > threshold and delta_bic < 0.0
            and not passes_raw_test(improvement_raw, raw_se))


def raw_lower_bound(improvement_raw: float, raw_se: float) -> float:
    """The raw held-out improvement's lower bound, ``RAW_EVIDENCE_Z`` standard errors below it."""
    return improvement_raw - RAW_EVIDENCE_Z * raw_se


def passes_raw_evidence(improvement: float, improvement_raw: float, threshold_raw_evidence: float,
                        raw_se: float = 0.0) -> bool:
    """The raw-evidence route: a raw held-out improvement whose lower bound (``raw_lower_bound``) is above
    ``threshold_raw_evidence``, and a positive profiled improvement.

    CHOICE (session 22): the profiled threshold asks what no recalibration the training allows could explain;
    an effect whose held-out footprint lies mostly along such a recalibration fails it however strongly the
    raw held-out error speaks for it (valve_hysteresis 41200: profiled 7.5 %, raw +59.6 +- 13.2 %; supply_droop
    51301: profiled 3.3 %, raw +57.6 +- 2.3 %). No recalibration of the nominal buys such a fall of the raw
    held-out error on records without an effect: the threshold is calibrated on their whole first-step rankings
    (``null_runs.raw_evidence_threshold``), like the other two. The profiled improvement must still be positive,
    so some of the structure is the effect's own, and side evidence that contradicts still vetoes
    (``naming_route``). A standard error of 0 (none known) makes the bound the improvement itself.
    CHOICE (session 23): no BIC. Session 22 also asked for a BIC lower by ``BIC_DECISIVE``; that refused the
    polytropic index of benchmark gas_polytropic 701 (raw +28.1 +- 3.9 %, BIC +5.8), where the training beats,
    at one deflection, cannot split the index from the air volume and the held-out beats, at others, can: the
    held-out beats are the issue's test, as for ``passes_alone``. Without the BIC the largest lower bound on the
    46 no-effect records is +0.58 %, so the threshold stays at its 5 % floor. The route was found by reading
    misses (41200 and 51301 in session 21, 701 in session 23); the replicates judge it (docs/synth.md)."""
    return bool(raw_lower_bound(improvement_raw, raw_se) > threshold_raw_evidence and improvement > 0.0)


def passes_alone(improvement: float, improvement_raw: float, threshold_alone: float, raw_se: float = 0.0) -> bool:
    """The held-out test alone: an improvement above ``threshold_alone`` and a raw held-out error not worse.

    CHOICE (session 17): an effect that shows only in rare events (a supply that droops with the opening shows
    where a set-point change swings the valve across its range) cannot be supported by the training's BIC when
    the training beats hold one such event or none, however well the held-out beats that hold one confirm it
    (benchmark supply_droop 3302: 64 % of the held-out structure removed, training BIC +1.4). The held-out beats
    are the test the issue names; the BIC guards the weaker improvements. So a larger held-out improvement
    names a family on its own, at a threshold calibrated like the other on records without any effect, on what
    the raw test lets through there whatever the BIC (``null_runs.alone_threshold``). Only the raw test stands
    beside it, never waived by side evidence (that is computed only where the BIC is lower); a ``contradicted``
    verdict still vetoes (``passes_naming_tests``). A nominal whose threshold file has no
    ``heldout_improvement_alone`` (the Windkessel's) has no such test (infinite)."""
    return bool(improvement > threshold_alone and passes_raw_test(improvement_raw, raw_se))


def passes_raw_test(improvement_raw: float, raw_se: float = 0.0) -> bool:
    """The raw held-out error is not worse: its improvement is above ``-RAW_WORSE_Z`` standard errors.

    CHOICE (session 11): not worse beyond its uncertainty, where it was "lower". The raw test is there to
    stop a hypothesis whose held-out replay goes astray (gas_polytropic 1004: -457 %), and a strict "lower"
    is a coin toss for an effect whose held-out signal is a small part of the noise and of the calibration's
    own drift (series_resistance 2903: -1.7 % +- 1.5 % with the profiled improvement at 69 %). The standard
    error comes from the held-out beats' paired differences (``Engine.compare``); 0 (none known) is the
    strict test.
    CHOICE (session 25): kept at the first step too. Without it the ten samples would name 290 of 330 first
    where the engine names 287 (``verify.benchmarks.chamber_raw_test``: +4 -1, one of the four on the 90 records
    drawn after the question), and no no-effect record. But a name whose fit predicts the held-out beats worse
    than the nominal by more than its uncertainty is not one the held-out test supports, and the issue's test
    is the held-out prediction error; the page shows such a row as ``vetoed_by_raw_test``, with the calibrated
    parameter its fit moved (``nominal_shift``)."""
    return bool(improvement_raw > -RAW_WORSE_Z * raw_se) if raw_se > 0.0 else bool(improvement_raw > 0.0)


def _mask(n: int, windows) -> np.ndarray:
    m = np.zeros(n, dtype=bool)
    for a, b in windows:
        m[a:b] = True
    return m


def _starts(x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, n_fixed_sign: int) -> list[np.ndarray]:
    """The start, and for the newly added signed parameters a mirrored start (sign ambiguities)."""
    starts = [x0]
    for i in range(n_fixed_sign, x0.size):
        if lo[i] < 0 < hi[i] and x0[i] != 0:
            x1 = x0.copy()
            x1[i] = np.clip(-x0[i], lo[i], hi[i])
            starts.append(x1)
    return starts


def nominal_shift(base: Fit, f: Fit) -> dict | None:
    """The base model's parameter that a candidate's fit moved furthest, in the base fit's standard deviations:
    ``{"parameter", "from", "to", "z"}``, or None where no base parameter has a finite sigma.

    Reported, never a naming test. A candidate whose fit drags a calibrated parameter along a ridge the training
    beats leave loose can predict held-out beats at another set point worse although its own parameter is right
    (membrane_viscoelasticity 91701: R_v within 9 %, v_air0 +13.7 mL = 2.2 sigma, raw held-out error 135 % worse;
    docs/synth.md, session 24)."""
    best = None
    for n in base.names:
        s = base.sigma.get(n)
        if n not in f.theta or s is None or not np.isfinite(s) or s <= 0.0:
            continue
        z = (f.theta[n] - base.theta[n]) / s
        if best is None or abs(z) > abs(best["z"]):
            best = {"parameter": n, "from": float(base.theta[n]), "to": float(f.theta[n]), "z": float(z)}
    return best


def _rank_row(a: Augmentation, f: Fit, cmp: dict, base: Fit, groups: dict) -> dict:
    eff = {n.split(".", 1)[1]: {"value": f.theta[n], "sigma": f.sigma[n]}
           for n in f.names if n.startswith(a.key + ".")}
    return {"family": a.name, "variant": a.channel or "", "key": a.key, "applicable": True,
            "n_params": len(eff), "heldout_improvement_pct": 100.0 * cmp["heldout_improvement"],
            "heldout_improvement_raw_pct": 100.0 * cmp["heldout_improvement_raw"],
            "heldout_improvement_raw_se_pct": 100.0 * cmp.get("heldout_improvement_raw_se", 0.0),
            "heldout_improvement_unprofiled_pct": 100.0 * cmp["heldout_improvement_unprofiled"],
            "delta_aic": cmp["delta_aic"], "delta_bic": cmp["delta_bic"], "significant": cmp["significant"],
            "parameters": eff, "aliases": [k for k in groups.get(a.key, []) if k != a.key],
            "nominal_shift": nominal_shift(base, f),
            **{k: cmp[k] for k in ("side_evidence", "raw_test_waived", "named_on_heldout_alone", "named_on_raw_evidence",
                                   "vetoed_by_raw_test") if k in cmp}}


def _param_table(f: Fit, nominal_params: list[Param]) -> dict:
    out = {}
    units = {p.name: p.unit for p in nominal_params}
    for n, p in zip(f.names, f.params):
        out[n] = {"value": f.theta[n], "sigma": f.sigma[n], "unit": units.get(n, p.unit), "description": p.description,
                  "at_bound": at_bound(f.theta[n], p)}
    return out


def at_bound(value: float, p: Param) -> bool:
    """Whether a fitted value sits on one of its bounds, to a millionth of its range (an absolute
    tolerance would call every parameter of order 1e-9, a valve conductance, at its bound)."""
    tol = 1e-6 * (p.upper - p.lower)
    return bool(abs(value - p.lower) <= tol or abs(p.upper - value) <= tol)


def load_threshold(nominal: NominalModel) -> dict:
    """The nominal's calibrated naming threshold (thresholds/<file>), or the stated fallback."""
    if nominal.threshold_file:
        path = THRESHOLD_DIR / nominal.threshold_file
        if path.exists():
            data = json.loads(path.read_text())
            out = {"heldout_improvement": float(data["heldout_improvement"]),
                   "unexplained_chi2": float(data["unexplained_chi2"]), "calibrated": True,
                   "how": data.get("how", ""), "file": path.name}
            for key in ("heldout_improvement_alone", "heldout_improvement_later", "heldout_improvement_alone_later",
                        "raw_evidence_lower_bound"):
                if key in data:
                    out[key] = float(data[key])
            for key in ("how_later", "how_raw_evidence"):
                if key in data:
                    out[key] = data[key]
            return out
    return dict(DEFAULT_THRESHOLD, calibrated=False, how="not calibrated: fallback values")


def diagnose(recording, nominal: NominalModel, **kw) -> Diagnosis:
    """Prepare a recording for a nominal model and run the whole diagnosis."""
    data = nominal.prepare(recording)
    return Engine(nominal, data, **kw).run()
