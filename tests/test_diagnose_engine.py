"""The diagnosis engine and the Windkessel nominal against independent truths.

Truths come from analytic solutions and from synth_lumped (its own RK4 0.25 ms
integrator, its own orifice solver and lag), never from the engine's output.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import find_peaks

from verify.diagnose.augmentations.sensor_lag import _lag_windows
from verify.diagnose.augmentations.series_resistance import SeriesResistance
from verify.diagnose.base import EFFECT_NAMES, Augmentation, Param, Prepared, augmentation_classes
from verify.diagnose.engine import Engine, diagnose
from verify.diagnose.nominal.windkessel import Windkessel2
from verify.diagnose.synth_lumped import make_recording

NOM = Windkessel2()
ROOT = Path(__file__).resolve().parents[1]
EFFECTS_MD = ROOT.parent / "shared" / "effects.md"


def _prepared(q: np.ndarray, p0: float, fs: float = 250.0) -> Prepared:
    n = q.size
    p = np.full(n, p0)
    return Prepared(t_s=np.arange(n) / fs, fs_hz=fs, inputs={"q_in_mLs": q}, outputs={"p_central_mmHg": p},
                    regime={}, beat_starts=np.array([0, n]), noise_sd={"p_central_mmHg": 0.1},
                    bandwidth_hz={}, meta={"p_ref_mmHg": p0}, aux={"p_state": p, "dq_dt": np.gradient(q, 1 / fs)})


def test_predictor_matches_the_analytic_windkessel():
    R, C, Pv, Q0, P0 = 0.9, 1.3, 8.0, 90.0, 40.0
    fs = 250.0
    n = 1500
    t = np.arange(n) / fs
    theta = {"R_mmHg_s_per_mL": R, "C_mL_per_mmHg": C, "P_venous_mmHg": Pv}
    p = NOM.predict(theta, _prepared(np.full(n, Q0), P0), [], [(0, n)])["p_central_mmHg"]
    exact = Pv + Q0 * R + (P0 - Pv - Q0 * R) * np.exp(-t / (R * C))
    np.testing.assert_allclose(p, exact, rtol=0, atol=2e-4 * abs(P0 - Pv - Q0 * R))
    # sinusoidal flow: steady-state amplitude |Z| = R / sqrt(1 + (w R C)^2) (plus Zc with series_resistance)
    w = 2 * np.pi * 2.0
    m = 5000  # 20 s: the start transient (RC = 1.2 s) has died out in the last 2 s
    q = 100 * np.sin(w * np.arange(m) / fs)
    p = NOM.predict(theta, _prepared(q, Pv), [], [(0, m)])["p_central_mmHg"]
    amp = (p[-500:].max() - p[-500:].min()) / 2
    assert amp == pytest.approx(100 * R / np.sqrt(1 + (w * R * C) ** 2), rel=2e-3)
    zc = SeriesResistance()
    theta2 = dict(theta, **{"series_resistance.Zc_mmHg_s_per_mL": 0.05})
    p3 = NOM.predict(theta2, _prepared(np.full(n, Q0), P0), [zc], [(0, n)])["p_central_mmHg"]
    # the tap reads Zc*Q0 above the node; the node starts at P0 - Zc*Q0
    exact3 = Pv + Q0 * R + (P0 - 0.05 * Q0 - Pv - Q0 * R) * np.exp(-t / (R * C)) + 0.05 * Q0
    np.testing.assert_allclose(p3, exact3, atol=2e-4 * abs(P0 - Pv - Q0 * R))


def test_sensor_lag_is_a_first_order_step_response():
    dt, tau = 0.004, 0.03
    x = np.r_[0.0, np.ones(199)]
    y = np.empty_like(x)
    _lag_windows(x, tau, dt, np.array([0]), np.array([x.size]), y)
    t = np.arange(x.size) * dt
    exact = 1 - np.exp(-(t - dt / 2) / tau)  # Tustin of a ramp-in step is centred half a step later
    np.testing.assert_allclose(y[5:], exact[5:], atol=0.01)


def test_recovers_planted_windkessel_parameters_and_says_none_on_clean_data():
    for seed in (3, 5):
        rec, truth = make_recording(None, seed)
        d = diagnose(rec, NOM)
        assert d.effect == "none", (seed, d.effects, d.ranking[:2])
        p = d.parameters["final"]
        assert p["R_mmHg_s_per_mL"]["value"] == pytest.approx(truth.nominal["R_mmHg_s_per_mL"], rel=0.03)
        assert p["C_mL_per_mmHg"]["value"] == pytest.approx(truth.nominal["C_mL_per_mmHg"], rel=0.03)
        assert p["P_venous_mmHg"]["value"] == pytest.approx(truth.nominal["P_venous_mmHg"], abs=1.5)
        assert set(d.fit) >= {"train_before", "train_after", "heldout_before", "heldout_after"}


@pytest.mark.parametrize("family,key,param", [
    ("series_resistance", "series_resistance", "Zc_mmHg_s_per_mL"),
    ("fluid_inertance", "fluid_inertance", "L_mmHg_s2_per_mL"),
    ("membrane_nonlinear_elasticity", "membrane_nonlinear_elasticity", "b_per_mmHg"),
    ("sensor_lag", "sensor_lag[p_central_mmHg]", "tau_s"),
    ("orifice_law", "orifice_law", "K_mmHg_s2_per_mL2"),
])
def test_names_a_clearly_planted_family_and_recovers_its_parameter(family, key, param):
    rec, truth = make_recording(family, 41, duration_s=40.0, size_over_noise=3.0)
    d = diagnose(rec, NOM)
    assert d.effect == family, (d.effects, [(r["key"], r["heldout_improvement_pct"]) for r in d.ranking[:3]])
    assert d.parameters["named_keys"][0] == key
    fitted = d.parameters["final"][f"{key}.{param}"]["value"]
    assert fitted == pytest.approx(truth.effect_params[param], rel=0.2)
    assert d.fit["heldout_after"]["p_central_mmHg"] < d.fit["heldout_before"]["p_central_mmHg"]


def test_structure_no_family_explains_is_unexplained_and_located():
    rec, _ = make_recording(None, 9, duration_s=40.0)
    # a reflected-wave-like bump 0.30 s after every flow peak: no lumped family makes it
    pk, _ = find_peaks(rec.q_in_mLs, height=0.6 * rec.q_in_mLs.max(), distance=300)
    bump = np.zeros_like(rec.t_s)
    for k in pk:
        bump += 1.5 * np.exp(-0.5 * ((rec.t_s - rec.t_s[k] - 0.30) / 0.03) ** 2)
    rec.p_central_mmHg = rec.p_central_mmHg + bump
    d = diagnose(rec, NOM)
    assert "unexplained" in d.effects and d.unexplained
    u = d.unexplained["p_central_mmHg"]
    period = np.median(np.diff(pk)) / 1000.0
    # where the bump sits in the beat (onsets precede the flow peak by about a tenth of a second)
    intervals = u["phase_intervals_z_gt_3"]
    assert intervals, u
    centre = max(intervals, key=lambda ab: ab[1] - ab[0])
    assert 0.25 / period < (centre[0] + centre[1]) / 2 < 0.6 / period


def _series_stand_in(family: str) -> type[Augmentation]:
    class Series(Augmentation):  # Zc * Q under any family's name: two of them are the same hypothesis
        name = family
        description = "test stand-in"
        hooks = frozenset({"series"})

        def parameters(self, nominal, data):
            return [Param("Z_mmHg_s_per_mL", "mmHg s/mL", 0.005, 0.0, 1.0, "", 0.01)]

        def apply(self, hook, payload, p, ctx):
            if hook != "series":
                return payload
            return dict(payload, drop_mmHg=payload["drop_mmHg"] + p["Z_mmHg_s_per_mL"] * payload["q_mLs"])
    return Series


def test_any_augmentation_class_plugs_in_without_touching_the_engine():
    HalfOhm = _series_stand_in("series_resistance")  # a stand-in family defined here, not in the registry

    rec, truth = make_recording("series_resistance", 42, duration_s=40.0, size_over_noise=3.0)
    eng = Engine(NOM, NOM.prepare(rec), families=[HalfOhm])
    d = eng.run()
    assert [r["key"] for r in d.ranking] == ["series_resistance"]
    assert d.effect == "series_resistance"
    z = d.parameters["final"]["series_resistance.Z_mmHg_s_per_mL"]["value"]
    assert z == pytest.approx(truth.effect_params["Zc_mmHg_s_per_mL"], rel=0.2)


def test_registry_uses_effects_md_names_and_reports_what_does_not_apply():
    classes = augmentation_classes()
    assert {c.name for c in classes} <= set(EFFECT_NAMES)
    if EFFECTS_MD.exists():
        names = re.findall(r"^\| `([a-z_]+)` \|", EFFECTS_MD.read_text(), flags=re.M)
        assert tuple(names) == EFFECT_NAMES
    rec, _ = make_recording(None, 11, duration_s=20.0)
    eng = Engine(NOM, NOM.prepare(rec))
    na = {r["family"]: r["reason"] for r in eng.not_applicable}
    assert "sensor_gain_offset" in na and "not identifiable" in na["sensor_gain_offset"]
    keys = {a.key for a in eng.candidates}
    assert {"series_resistance", "fluid_inertance", "orifice_law", "membrane_nonlinear_elasticity",
            "sensor_lag[q_in_mLs]", "sensor_lag[p_central_mmHg]", "channel_skew[q_in_mLs]"} == keys


def test_concurrent_candidate_fits_give_the_serial_result(monkeypatch):
    """The forward search's candidates are fitted on threads: the verdict, the ranking and every
    fitted number must be what the serial search gives."""
    from verify.diagnose import engine as E

    rec, _ = make_recording("series_resistance", 41, duration_s=40.0, size_over_noise=3.0)
    monkeypatch.setattr(E, "FIT_THREADS", 1)
    serial = diagnose(rec, NOM)
    monkeypatch.setattr(E, "FIT_THREADS", 3)
    threaded = diagnose(rec, NOM)
    assert threaded.effects == serial.effects and threaded.parameters == serial.parameters
    assert [r.get("heldout_improvement_pct") for r in threaded.ranking] == \
        [r.get("heldout_improvement_pct") for r in serial.ranking]


def test_a_bad_thread_count_names_the_variable(monkeypatch):
    from ref.errors import KitError
    from verify.diagnose import engine as E

    monkeypatch.setattr(E, "FIT_THREADS", None)
    monkeypatch.setenv("COMPLIANCE_DIAG_THREADS", "two")
    with pytest.raises(KitError, match="COMPLIANCE_DIAG_THREADS.*two"):
        E.fit_threads()


def test_profiled_comparison_discounts_a_calibration_error_but_keeps_a_planted_effect():
    """Profiling over the base fit's parameters: a held-out gain that only moving the nominal's own
    parameters buys is not counted; a planted family's held-out gain is."""
    rec, _ = make_recording("series_resistance", 41, duration_s=40.0, size_over_noise=3.0)
    eng = Engine(NOM, NOM.prepare(rec))
    fitted = eng.fit([])
    # a base with R 0.5 % off the fit: refitting R (the 'candidate' = the fit) recovers held-out structure
    off = dict(fitted.theta, R_mmHg_s_per_mL=1.005 * fitted.theta["R_mmHg_s_per_mL"])
    base = eng.evaluate(off, [], like=fitted)
    basis = eng.profile_basis(base)
    assert basis.a.shape[1] == len(fitted.names)
    cmp = eng.compare(base, fitted, basis)
    assert cmp["heldout_improvement_unprofiled"] > 0.05
    assert abs(cmp["heldout_improvement"]) < 0.1 * cmp["heldout_improvement_unprofiled"]
    # the planted series resistance, fitted on the training beats, still removes most of the structure
    zc = next(a for a in eng.candidates if a.key == "series_resistance")
    cand = eng.fit([zc], start=fitted.theta)
    prof = eng.compare(fitted, cand, eng.profile_basis(fitted))
    assert prof["heldout_improvement"] > 0.5, prof


def test_a_tie_names_by_effects_order_but_never_a_hypothesis_that_fails_the_tests(monkeypatch):
    rec, _ = make_recording("series_resistance", 42, duration_s=40.0, size_over_noise=3.0)
    fams = [_series_stand_in("series_resistance"), _series_stand_in("membrane_nonlinear_elasticity")]
    fams[0].bench_check = "a second tap{channel}"  # the twin states none: only this one is offered
    d = Engine(NOM, NOM.prepare(rec), families=fams).run()
    # identical hypotheses tie on the held-out beats and in BIC: the first in effects.md order is named
    assert d.effect == "membrane_nonlinear_elasticity"
    assert d.aliases and d.aliases[0]["indistinguishable_from"] == ["series_resistance"]
    assert d.aliases[0]["bench_checks"] == {"series_resistance": "a second tap"}
    from verify.diagnose.report_page import fragment

    page = fragment(d, "")
    assert "To tell them apart on the bench" in page and "<code>series_resistance</code>: a second tap" in page
    # the same tie where the twin fails a naming test (as if its BIC were higher): it is no alternative
    real = Engine.compare

    def twin_fails(self, base, cand, basis=None, step=1):
        out = real(self, base, cand, basis, step)
        if cand.augs and cand.augs[-1].name == "membrane_nonlinear_elasticity":
            out["significant"] = False
        return out

    monkeypatch.setattr(Engine, "compare", twin_fails)
    d = Engine(NOM, NOM.prepare(rec), families=fams).run()
    assert d.effect == "series_resistance" and not d.aliases
    # the ranking still shows the held-out tie, marked as no alternative, and offers no bench check
    assert "To tell them apart" not in fragment(d, "")
    assert "(held-out ties: membrane_nonlinear_elasticity, not significant)" in fragment(d, "")

    def twin_bic_higher(self, base, cand, basis=None, step=1):
        out = real(self, base, cand, basis, step)
        if cand.augs and cand.augs[-1].name == "membrane_nonlinear_elasticity":
            out["delta_bic"] += 20.0  # very strong evidence against it on the training beats
        return out

    monkeypatch.setattr(Engine, "compare", twin_bic_higher)
    d = Engine(NOM, NOM.prepare(rec), families=fams).run()
    assert d.effect == "series_resistance"
    assert d.aliases[0]["indistinguishable_from"] == ["membrane_nonlinear_elasticity"]


def test_at_bound_is_judged_on_the_parameter_s_own_range():
    """A valve conductance of 8.9e-9 inside [2e-9, 5e-8] is not at a bound (np.isclose's absolute 1e-8
    tolerance said it was); the bounds themselves, and a millionth of the range from them, are."""
    from verify.diagnose.engine import at_bound

    valve_c = Param("valve_C", "m^3/(s Pa)", 1e-8, 2e-9, 5e-8, "valve conductance", 1e-9)
    assert not at_bound(8.87e-9, valve_c)
    assert not at_bound(2.1e-9, valve_c)
    assert at_bound(2e-9, valve_c) and at_bound(5e-8, valve_c)
    assert at_bound(5e-8 - 1e-15, valve_c)
    area = Param("area", "in^2", 0.03, 0.015, 0.048, "orifice area", 0.001)
    assert not at_bound(0.0286, area) and at_bound(0.048, area)


def test_the_ridge_profile_discounts_a_parameter_error_only_as_far_as_the_training_allows():
    """Profile.outside: with no prior it is the free projection; with the training's precision a held-out
    residual along a parameter's column is discounted when it is within that parameter's sigma and kept
    when it is many sigma beyond it."""
    from verify.diagnose.engine import Profile

    rng = np.random.default_rng(3)
    a = np.linalg.qr(rng.normal(size=(150, 2)))[0]  # two unit-norm columns
    ok, sc = np.ones(150, bool), np.full(150, 10.0)  # z = 10 x (J-space): one coefficient unit = 10 z-units
    x = 3.0 * a[:, 0] + 0.01 * rng.normal(size=150)
    free = x - a @ np.linalg.lstsq(a, x, rcond=None)[0]
    assert np.allclose(Profile(a, None).outside(x, ok, sc), free)
    assert np.allclose(Profile(a, np.zeros((2, 2))).outside(x, ok, sc), free, atol=1e-9)
    # the training allows 3 coefficient units (sigma 3): most of the residual is a calibration error
    within = Profile(a, np.diag([1 / 3.0 ** 2, 1.0])).outside(x, ok, sc)
    assert within @ within < 0.01 * (x @ x)
    # it allows 0.03 (sigma 0.03, the move is 100 sigma): the residual is kept, as an effect would be
    beyond = Profile(a, np.diag([1 / 0.03 ** 2, 1.0])).outside(x, ok, sc)
    assert beyond @ beyond > 0.5 * (x @ x)


def test_independent_evidence_decides_a_tie_vetoes_a_contradiction_and_stands_in_for_the_raw_test(monkeypatch):
    rec, _ = make_recording("series_resistance", 42, duration_s=40.0, size_over_noise=3.0)
    fams = [_series_stand_in("series_resistance"), _series_stand_in("membrane_nonlinear_elasticity")]
    verdicts: dict[str, str] = {}
    seen: list[tuple] = []

    class WithEvidence(Windkessel2):  # a nominal whose side evidence says what the test sets, per family
        def side_evidence(self, data, windows, base, cand):
            seen.append((tuple(a.name for a in base[1]), tuple(a.name for a in cand[1])))
            name = cand[1][-1].name
            return {"verdict": verdicts[name], "what": "test stand-in"} if name in verdicts else None

    nom = WithEvidence()
    # a tie the effects.md order would give to membrane_nonlinear_elasticity goes to the supported twin
    verdicts.update(series_resistance="supported")
    d = Engine(nom, nom.prepare(rec), families=fams).run()
    assert d.effect == "series_resistance"
    assert d.aliases[0]["indistinguishable_from"] == ["membrane_nonlinear_elasticity"]
    assert "independent evidence supports (test stand-in)" in d.aliases[0]["why"]
    assert ((), ("series_resistance",)) in seen  # asked candidate against the current fit (the nominal)
    # a contradicted hypothesis is not named, and is no alternative in a tie; the ranking keeps it, marked
    verdicts.clear()
    verdicts.update(membrane_nonlinear_elasticity="contradicted")
    d = Engine(nom, nom.prepare(rec), families=fams).run()
    assert d.effect == "series_resistance" and not d.aliases
    row = next(r for r in d.ranking if r.get("key") == "membrane_nonlinear_elasticity")
    assert row["side_evidence"]["verdict"] == "contradicted" and not row["significant"]
    from verify.diagnose.report_page import fragment

    assert "no (contradicted by test stand-in)" in fragment(d, "")
    # a hypothesis that fails only the raw held-out test is named when the evidence supports it, not otherwise
    real = Engine.compare

    def raw_fails(self, base, cand, basis=None, step=1):
        out = real(self, base, cand, basis, step)
        if cand.augs:
            out["heldout_improvement_raw"] = -0.001  # ten standard errors worse
            out["heldout_improvement_raw_se"] = 0.0001
            out["significant"] = False
        return out

    monkeypatch.setattr(Engine, "compare", raw_fails)
    one = [_series_stand_in("series_resistance")]
    for verdict, named in (("supported", True), ("undecided", False), ("contradicted", False)):
        verdicts.clear()
        verdicts.update(series_resistance=verdict)
        d = Engine(nom, nom.prepare(rec), families=one).run()
        assert (d.effect == "series_resistance") is named, (verdict, d.effect)
        row = next(r for r in d.ranking if r.get("key") == "series_resistance")
        assert row.get("raw_test_waived", False) is named
        assert ("raw held-out test waived" in fragment(d, "")) is named
        # the threshold and the BIC passed, so only the raw test stopped an undecided one; the page says so
        assert row.get("vetoed_by_raw_test", False) is (verdict == "undecided")
        assert ("(the raw held-out error is 0.1 % worse)" in fragment(d, "")) is (verdict == "undecided")


def test_a_candidate_s_largest_move_of_a_calibrated_parameter_is_reported_in_sigmas():
    """nominal_shift: the base parameter the candidate moved furthest, in the base fit's sigmas (a parameter
    without a finite sigma is skipped); the page shows it from 2 sigma, with a note where the raw test stopped it."""
    from types import SimpleNamespace

    from verify.diagnose.engine import nominal_shift
    from verify.diagnose.report_page import _shift, _shift_notes

    base = SimpleNamespace(names=["v_air0_mL", "valve_C", "stuck"], theta={"v_air0_mL": 500.0, "valve_C": 1e-8,
                                                                           "stuck": 1.0},
                           sigma={"v_air0_mL": 7.0, "valve_C": 1e-10, "stuck": float("nan")})
    cand = SimpleNamespace(theta={"v_air0_mL": 514.0, "valve_C": 0.99e-8, "stuck": 50.0, "fam.R_v": 1.4e5})
    sh = nominal_shift(base, cand)
    assert sh["parameter"] == "v_air0_mL" and sh["z"] == pytest.approx(2.0) and sh["to"] == 514.0
    cand.theta["valve_C"] = 0.97e-8  # -3 sigma: now the furthest, whatever its sign
    assert nominal_shift(base, cand)["parameter"] == "valve_C"
    assert nominal_shift(SimpleNamespace(names=["stuck"], theta={"stuck": 1.0}, sigma={"stuck": 0.0}), cand) is None
    row = {"key": "membrane_viscoelasticity", "heldout_improvement_pct": 85.4, "heldout_improvement_raw_pct": -135.1,
           "delta_bic": -47.3, "vetoed_by_raw_test": True,
           "nominal_shift": {"parameter": "v_air0_mL", "from": 499.75, "to": 513.41, "z": 2.02}}
    assert _shift(row) == "; moved v_air0_mL 499.8 -> 513.4 (+2.0 sigma)"
    note = _shift_notes([row])
    assert "135.1 % worse" in note and "+2.0 sigma" in note and "spans the set points" in note
    small = dict(row, nominal_shift=dict(row["nominal_shift"], z=1.5))
    assert _shift(small) == "" and _shift_notes([small]) == ""
    assert _shift_notes([dict(row, vetoed_by_raw_test=False)]) == ""  # shown in the table, not as a note


def test_the_naming_tests_are_one_predicate_the_engine_and_the_threshold_calibration_share():
    """passes_naming_tests is what compare, _side_evidence and both calibrations (null_runs) apply: every test must hold,
    a contradiction vetoes, support stands in for the raw test only; and on the committed chamber benchmark
    (written by the engine before the rules were gathered into it) it gives every ranking row's verdict."""
    import json

    from verify.diagnose.null_runs import would_pass_other_tests
    from verify.diagnose.engine import (RAW_EVIDENCE_Z, THRESHOLD_DIR, naming_route, passes_naming_tests,
                                        passes_raw_evidence)

    ok = dict(improvement=0.2, improvement_raw=0.01, delta_bic=-5.0, threshold=0.05)
    assert passes_naming_tests(**ok)
    for field, bad in (("improvement", 0.05), ("improvement_raw", 0.0), ("delta_bic", 0.0)):
        assert not passes_naming_tests(**dict(ok, **{field: bad})), field
    assert not passes_naming_tests(**ok, verdict="contradicted")
    assert passes_naming_tests(**ok, verdict="undecided")
    assert passes_naming_tests(**dict(ok, improvement_raw=-0.02), verdict="supported")
    assert not passes_naming_tests(**dict(ok, improvement_raw=-0.02), verdict="undecided")
    for field, bad in (("improvement", 0.01), ("delta_bic", 1.0)):  # support waives the raw test, nothing else
        assert not passes_naming_tests(**dict(ok, **{field: bad}), verdict="supported"), field
    # the held-out test alone: above its own threshold the BIC is not asked; the raw test and a veto still are
    unsupported = dict(ok, delta_bic=3.0)
    assert not passes_naming_tests(**unsupported) and not passes_naming_tests(**unsupported, threshold_alone=0.25)
    assert passes_naming_tests(**unsupported, threshold_alone=0.15)
    assert not passes_naming_tests(**dict(unsupported, improvement_raw=-0.02), threshold_alone=0.15)
    assert not passes_naming_tests(**dict(unsupported, improvement_raw=-0.02), verdict="supported",
                                   threshold_alone=0.15)  # support does not waive the raw test there
    assert not passes_naming_tests(**unsupported, verdict="contradicted", threshold_alone=0.15)
    # the raw evidence: below both thresholds, a raw lower bound above its own names it, whatever the BIC
    strong = dict(improvement=0.03, improvement_raw=0.50, delta_bic=+6.0, threshold=0.05, raw_se=0.10)
    low = 0.50 - RAW_EVIDENCE_Z * 0.10  # 0.304
    assert not passes_naming_tests(**strong) and not passes_naming_tests(**strong, threshold_alone=0.04)
    assert passes_naming_tests(**strong, threshold_raw_evidence=low - 0.01)
    assert naming_route(**strong, threshold_raw_evidence=low - 0.01) == "raw_evidence"
    assert not passes_naming_tests(**strong, threshold_raw_evidence=low + 0.01)
    for bic in (-30.0, 0.0, +30.0):  # the BIC is not asked
        assert naming_route(**dict(strong, delta_bic=bic), threshold_raw_evidence=0.05) == "raw_evidence", bic
    assert not passes_naming_tests(**dict(strong, improvement=0.0), threshold_raw_evidence=0.05)
    assert not passes_naming_tests(**strong, verdict="contradicted", threshold_raw_evidence=0.05)
    assert passes_raw_evidence(0.03, 0.5, 0.49) and not passes_raw_evidence(0.03, 0.5, 0.5)  # se 0
    # a candidate the gated test names is marked gated whatever the other two say
    assert naming_route(**ok, threshold_alone=0.1, threshold_raw_evidence=-1.0) == "gated"
    assert naming_route(**unsupported, threshold_alone=0.15, threshold_raw_evidence=-1.0) == "alone"

    thr = json.loads((THRESHOLD_DIR / "chamber.json").read_text())
    thr_pct, alone_pct = 100.0 * thr["heldout_improvement"], 100.0 * thr["heldout_improvement_alone"]
    raw_pct = 100.0 * thr["raw_evidence_lower_bound"]
    rows = [r for line in (ROOT / "data" / "benchmarks" / "chamber.jsonl").read_text().splitlines()
            for r in json.loads(line)["ranking"]]
    assert len(rows) > 1000 and 0 < sum(r["significant"] for r in rows) < len(rows)
    for r in rows:
        verdict = (r.get("side_evidence") or {}).get("verdict")
        args = (r["heldout_improvement_pct"], r["heldout_improvement_raw_pct"], r["delta_bic"])
        se = r.get("heldout_improvement_raw_se_pct", 0.0)
        route = naming_route(*args, thr_pct, verdict, se, alone_pct, raw_pct)  # all first-step rows
        assert (route is not None) is r["significant"], r["key"]
        assert r.get("named_on_heldout_alone", False) is (route == "alone"), r["key"]
        assert r.get("named_on_raw_evidence", False) is (route == "raw_evidence"), r["key"]
        assert would_pass_other_tests(r) is passes_naming_tests(*args, -np.inf, verdict, se)


def test_the_raw_held_out_test_fails_only_a_candidate_worse_beyond_its_standard_error():
    """passes_raw_test: worse than -RAW_WORSE_Z standard errors fails, within them passes, no error known is the
    strict test; compare takes the error from the held-out beats' shares of J_raw, which add up to it."""
    from verify.diagnose.engine import RAW_WORSE_Z, passes_raw_test

    assert passes_raw_test(-0.9 * RAW_WORSE_Z * 0.01, 0.01) and not passes_raw_test(-1.1 * RAW_WORSE_Z * 0.01, 0.01)
    assert passes_raw_test(1e-6) and not passes_raw_test(-1e-6) and not passes_raw_test(0.0)
    rec, _ = make_recording("series_resistance", 42, duration_s=40.0, size_over_noise=3.0)
    eng = Engine(NOM, NOM.prepare(rec))
    base = eng.fit([])
    cand = eng.fit([next(a for a in eng.candidates if a.key == "series_resistance")], start=base.theta)
    for f in (base, cand):
        per_beat = f.metrics["J_raw_per_beat"]
        assert per_beat.size == len(eng.beats_held) and np.all(per_beat > 0)
        assert np.isclose(per_beat.sum(), f.metrics["J_raw"], rtol=1e-12)
    cmp = eng.compare(base, cand)
    share = (base.metrics["J_raw_per_beat"] - cand.metrics["J_raw_per_beat"]) / base.metrics["J_raw"]
    assert np.isclose(share.sum(), cmp["heldout_improvement_raw"], rtol=1e-9)
    assert 0 < cmp["heldout_improvement_raw_se"] < abs(cmp["heldout_improvement_raw"])  # a planted effect: clear
    # the ranking row and the page carry it
    from verify.diagnose.report_page import fragment

    d = eng.run()
    row = next(r for r in d.ranking if r.get("key") == "series_resistance")
    assert row["heldout_improvement_raw_se_pct"] > 0
    assert f"{row['heldout_improvement_raw_pct']:.2f} +- {row['heldout_improvement_raw_se_pct']:.2f} %" in fragment(d, "")


def test_a_family_the_bic_does_not_support_is_named_on_a_large_enough_held_out_improvement_alone():
    """Engine wiring of passes_alone: with the gated test shut (an infinite threshold) a planted series resistance
    is named only through the held-out-alone threshold, marked so in its ranking row and on the page; with that
    threshold above its improvement, or absent, the answer is none."""
    from verify.diagnose.report_page import fragment

    rec, _ = make_recording("series_resistance", 42, duration_s=40.0, size_over_noise=3.0)
    data = NOM.prepare(rec)
    fams = [SeriesResistance]
    d = Engine(NOM, data, families=fams, threshold={"heldout_improvement": np.inf, "heldout_improvement_alone": 0.05,
                                                    "unexplained_chi2": np.inf}).run()
    row = next(r for r in d.ranking if r.get("key") == "series_resistance")
    assert d.effect == "series_resistance" and row["named_on_heldout_alone"] and row["heldout_improvement_pct"] > 5
    page = fragment(d, "")
    assert "named on the held-out test alone" in page and "a held-out improvement above 5.0 %" in page
    for alone in (row["heldout_improvement_pct"] / 100 + 0.01, None):
        thr = {"heldout_improvement": np.inf, "unexplained_chi2": np.inf}
        if alone is not None:
            thr["heldout_improvement_alone"] = alone
        d = Engine(NOM, data, families=fams, threshold=thr).run()
        assert d.effect == "none" and not any(r.get("named_on_heldout_alone") for r in d.ranking), alone
        assert "named on the held-out test alone" not in fragment(d, "")
    # with both tests open, the BIC-supported path names it, and the row is not marked
    d = Engine(NOM, data, families=fams, threshold={"heldout_improvement": 0.05, "heldout_improvement_alone": 0.05,
                                                    "unexplained_chi2": np.inf}).run()
    row = next(r for r in d.ranking if r.get("key") == "series_resistance")
    assert d.effect == "series_resistance" and row["delta_bic"] < 0 and "named_on_heldout_alone" not in row


def test_a_family_below_both_thresholds_is_named_on_its_raw_evidence_at_the_first_step_only():
    """Engine wiring of passes_raw_evidence: with the gated and held-out-alone tests shut, a planted series
    resistance is named only through the raw-evidence threshold, marked so in its row and on the page; with that
    threshold above the raw improvement's lower bound, or absent, the answer is none; a later step never has it."""
    from verify.diagnose.engine import RAW_EVIDENCE_Z
    from verify.diagnose.report_page import fragment

    data = NOM.prepare(make_recording("series_resistance", 42, duration_s=40.0, size_over_noise=3.0)[0])
    fams = [SeriesResistance]
    shut = {"heldout_improvement": np.inf, "heldout_improvement_alone": np.inf, "unexplained_chi2": np.inf}
    d = Engine(NOM, data, families=fams, threshold=dict(shut, raw_evidence_lower_bound=0.05)).run()
    row = next(r for r in d.ranking if r.get("key") == "series_resistance")
    assert d.effect == "series_resistance" and row["named_on_raw_evidence"] and "named_on_heldout_alone" not in row
    low_pct = row["heldout_improvement_raw_pct"] - RAW_EVIDENCE_Z * row["heldout_improvement_raw_se_pct"]
    assert low_pct > 5.0
    page = fragment(d, "")
    assert "named on the raw evidence" in page and "95 % lower bound is above 5.0 %" in page
    for raw in (low_pct / 100 + 0.01, None):
        thr = dict(shut) if raw is None else dict(shut, raw_evidence_lower_bound=raw)
        d = Engine(NOM, data, families=fams, threshold=thr).run()
        assert d.effect == "none" and not any(r.get("named_on_raw_evidence") for r in d.ranking), raw
        assert "named on the raw evidence" not in fragment(d, "")
    eng = Engine(NOM, data, families=fams, threshold=dict(shut, raw_evidence_lower_bound=0.05))
    assert eng.raw_evidence_at(1) == 0.05 and eng.raw_evidence_at(2) == eng.raw_evidence_at(3) == np.inf


def _null_ranking_row(key, imp_pct, raw_pct, d_bic, se_pct=0.5, verdict=None):
    row = {"key": key, "heldout_improvement_pct": imp_pct, "heldout_improvement_raw_pct": raw_pct,
           "heldout_improvement_raw_se_pct": se_pct, "delta_bic": d_bic}
    if verdict:
        row["side_evidence"] = {"verdict": verdict}
    return row


def test_a_calibration_sets_its_threshold_on_what_the_other_naming_tests_let_through():
    """null_runs: the best family overall and the best of those passing the BIC and raw tests are told apart;
    the threshold is the margin over the second, floored; a contradicted candidate never counts."""
    from types import SimpleNamespace

    from verify.diagnose.null_runs import alone_threshold, gated_threshold, null_row, raw_evidence_threshold

    ranking = [_null_ranking_row("a", 30.0, 1.0, +4.0),            # a big improvement the BIC stops
               _null_ranking_row("b", 8.0, -3.0, -6.0, se_pct=0.5),  # raw worse by 6 standard errors
               _null_ranking_row("c", 6.0, 0.2, -2.0),              # passes both
               _null_ranking_row("d", 7.0, 0.3, -9.0, verdict="contradicted"),
               _null_ranking_row("e", 99.0, 5.0, -50.0)]            # a later step's row: not a candidate
    row = null_row(7, SimpleNamespace(ranking=ranking), 4)
    assert row == {"seed": 7, "best_family": "a", "best_improvement": 0.30, "best_gated_family": "c",
                   "best_gated_improvement": 0.06, "best_alone_family": "a", "best_alone_improvement": 0.30,
                   "best_raw_evidence_family": "a", "best_raw_evidence_lower_bound": pytest.approx(0.0002)}
    none_pass = null_row(8, SimpleNamespace(ranking=ranking[:2]), 2)
    assert none_pass["best_gated_family"] is None and none_pass["best_gated_improvement"] == 0.0
    assert gated_threshold([row, none_pass], floor=0.02, margin=1.5) == pytest.approx(0.09)
    assert gated_threshold([none_pass], floor=0.02, margin=1.5) == 0.02
    # without the BIC: the raw test and the veto still count; never below the gated threshold
    no_bic = null_row(9, SimpleNamespace(ranking=[ranking[1], ranking[3]]), 2)
    assert no_bic["best_alone_family"] is None and no_bic["best_alone_improvement"] == 0.0
    assert alone_threshold([row, none_pass], floor=0.02, margin=1.5) == pytest.approx(0.45)
    assert alone_threshold([no_bic], floor=0.02, margin=1.5) == 0.02
    # the raw evidence: the largest raw lower bound of a candidate with a positive improvement, whatever its BIC
    raw = null_row(10, SimpleNamespace(ranking=[_null_ranking_row("f", 2.0, 12.0, -30.0, se_pct=1.0),
                                                _null_ranking_row("g", 1.0, 20.0, +6.0, se_pct=2.0),
                                                _null_ranking_row("h", -1.0, 40.0, -90.0),  # improvement <= 0
                                                _null_ranking_row("j", 5.0, 60.0, -40.0, verdict="contradicted")]),
                   4)
    assert raw["best_raw_evidence_family"] == "g"
    assert raw["best_raw_evidence_lower_bound"] == pytest.approx((20.0 - 1.96 * 2.0) / 100)
    assert raw_evidence_threshold([raw, row], floor=0.05, margin=1.5) == pytest.approx(1.5 * 0.1608)
    assert raw_evidence_threshold([row], floor=0.05, margin=1.5) == 0.05  # a's +0.02 % is under the floor
    no_raw = null_row(11, SimpleNamespace(ranking=[_null_ranking_row("k", -0.5, 30.0, -50.0), ranking[3]]), 2)
    assert no_raw["best_raw_evidence_family"] is None and no_raw["best_raw_evidence_lower_bound"] is None
    assert raw_evidence_threshold([no_raw], floor=0.05, margin=1.5) == 0.05
    with pytest.raises(ValueError, match="first seed 3"):
        raw_evidence_threshold([{"seed": 3}], floor=0.05, margin=1.5)


def test_each_committed_threshold_is_its_calibration_rule_applied_to_its_own_null_runs():
    """thresholds/*.json were written by calibrate and calibrate_chamber: each held-out threshold is the gated
    rule on the per-seed rows it keeps, and its text states the same figure."""
    import json

    from verify.diagnose import calibrate, calibrate_chamber
    from verify.diagnose.engine import THRESHOLD_DIR, load_threshold
    from verify.diagnose.null_runs import alone_threshold, gated_threshold, later_thresholds, raw_evidence_threshold

    for name, mod in (("windkessel2.json", calibrate), ("chamber.json", calibrate_chamber)):
        j = json.loads((THRESHOLD_DIR / name).read_text())
        rows = j["null_runs"]
        assert len(rows) >= 8 and all("best_gated_improvement" in r for r in rows), name
        thr = gated_threshold(rows, mod.FLOOR, mod.MARGIN)
        assert j["heldout_improvement"] == pytest.approx(thr, rel=1e-12), name
        assert f"= {100 * thr:.2f} %" in j["how"], name
    # the chamber's held-out-alone threshold likewise; the Windkessel's calibration has none (no such test)
    j = json.loads((THRESHOLD_DIR / "chamber.json").read_text())
    alone = alone_threshold(j["null_runs"], calibrate_chamber.FLOOR, calibrate_chamber.MARGIN)
    assert j["heldout_improvement_alone"] == pytest.approx(alone, rel=1e-12) and alone >= j["heldout_improvement"]
    assert f"held-out-alone threshold = max(the first, {calibrate_chamber.MARGIN:g} x that) = {100 * alone:.2f} %" \
        in j["how"]
    assert "heldout_improvement_alone" not in json.loads((THRESHOLD_DIR / "windkessel2.json").read_text())
    assert not np.isfinite(load_threshold(NOM).get("heldout_improvement_alone", np.inf))
    # the chamber's raw-evidence threshold likewise (session 22); the Windkessel has no such test
    raw = raw_evidence_threshold(j["null_runs"], calibrate_chamber.FLOOR, calibrate_chamber.MARGIN)
    assert j["raw_evidence_lower_bound"] == pytest.approx(raw, rel=1e-12)
    assert f"raw-evidence threshold = max(5%, {calibrate_chamber.MARGIN:g} x that) = {100 * raw:.2f} %." \
        in j["how_raw_evidence"]
    assert "raw_evidence_lower_bound" not in load_threshold(NOM)
    # the chamber's later steps: the rule on its one-effect runs, each of whose first step named its effect
    later = j["later_runs"]
    assert len(later) >= 10 and all(r["first"].split("[")[0] == r["effect"] for r in later)
    pair = later_thresholds(later, (j["heldout_improvement"], j["heldout_improvement_alone"]), calibrate_chamber.MARGIN)
    assert (j["heldout_improvement_later"], j["heldout_improvement_alone_later"]) == pytest.approx(pair, rel=1e-12)
    assert f"= {100 * pair[0]:.2f} % and {100 * pair[1]:.2f} %." in j["how_later"]
    assert "heldout_improvement_later" not in json.loads((THRESHOLD_DIR / "windkessel2.json").read_text())
    # the seeds of both: the ranges each states, holding every run's seed (a later one planting its turn's family)
    ranges = j["null_seeds"]
    assert f"seeds {', '.join(f'{a}-{b}' for a, b in ranges)}:" in j["how"]
    assert j["how"].startswith(f"{sum(b - a + 1 for a, b in ranges)} synthetic bench recordings of "
                               f"{j['null_duration_s']:g} s without any effect")
    assert all(any(a <= r["seed"] <= b for a, b in ranges) for r in j["null_runs"])
    assert len(j["null_runs"]) == sum(b - a + 1 for a, b in ranges)  # every no-effect record is a run
    ranges = j["later_seeds"]
    assert f"seeds {', '.join(f'{a}-{b}' for a, b in ranges)}, the families" in j["how_later"]
    assert j["how_later"].startswith(f"{sum(b - a + 1 for a, b in ranges)} synthetic bench recordings of "
                                     f"{j['later_duration_s']:g} s with one effect")
    from verify.synth import FAMILIES
    for r in later:
        assert any(a <= r["seed"] <= b for a, b in ranges)
        assert r["effect"] == list(FAMILIES)[(r["seed"] - calibrate_chamber.LATER_SEED0) % len(FAMILIES)]


def test_a_later_step_has_its_own_thresholds_and_without_them_keeps_the_first_step_s():
    data = NOM.prepare(make_recording(None, 3, duration_s=20.0)[0])
    first = {"heldout_improvement": 0.05, "heldout_improvement_alone": 0.3, "unexplained_chi2": 4.0}
    eng = Engine(NOM, data, threshold=dict(first))
    assert eng.thresholds_at(1) == eng.thresholds_at(2) == eng.thresholds_at(3) == (0.05, 0.3)
    eng = Engine(NOM, data, threshold=dict(first, heldout_improvement_later=0.2, heldout_improvement_alone_later=0.5))
    assert eng.thresholds_at(1) == (0.05, 0.3) and eng.thresholds_at(2) == eng.thresholds_at(3) == (0.2, 0.5)
    eng = Engine(NOM, data, threshold={"heldout_improvement": 0.05, "unexplained_chi2": 4.0})
    assert eng.thresholds_at(2) == (0.05, np.inf)  # no alone test at any step (the Windkessel's file)


def test_a_false_second_name_calibration_counts_only_records_whose_first_step_named_their_effect():
    """null_runs.later_row / later_thresholds: the second step of a record whose first step named its one effect
    is a record of false second names; one whose first step named another family, or nothing, is not used.
    The later thresholds are the margin over what passed there, never below the first step's."""
    from types import SimpleNamespace

    from verify.diagnose.null_runs import later_row, later_thresholds

    step2 = [_null_ranking_row("sensor_gain_offset[w_mm]", 30.6, 0.2, +8.6),   # through the raw test alone
             _null_ranking_row("sensor_lag[w_mm]", 6.5, 0.1, -1.0),            # passes the gated tests
             _null_ranking_row("air_leak", 9.0, -4.0, -3.0, se_pct=1.0)]       # raw worse by 4 errors
    named = SimpleNamespace(steps=[{"added": "series_resistance", "ranking": []}, {"added": None, "ranking": step2}])
    row = later_row(2903, "series_resistance", named)
    assert row == {"seed": 2903, "effect": "series_resistance", "first": "series_resistance",
                   "best_family": "sensor_gain_offset[w_mm]", "best_improvement": pytest.approx(0.306),
                   "best_gated_family": "sensor_lag[w_mm]", "best_gated_improvement": pytest.approx(0.065),
                   "best_alone_family": "sensor_gain_offset[w_mm]", "best_alone_improvement": pytest.approx(0.306)}
    channel = SimpleNamespace(steps=[{"added": "sensor_lag[w_mm]", "ranking": []}, {"added": None, "ranking": step2}])
    assert later_row(1, "sensor_lag", channel)["first"] == "sensor_lag[w_mm]"  # a channel variant is its family
    for wrong in (SimpleNamespace(steps=[{"added": "channel_skew[p_fluid_mmHg]", "ranking": []},
                                         {"added": None, "ranking": step2}]),
                  SimpleNamespace(steps=[{"added": None, "ranking": step2}])):
        assert later_row(2903, "series_resistance", wrong) is None
    gated, alone = later_thresholds([row], (0.05, 0.2987), margin=1.25)
    assert gated == pytest.approx(1.25 * 0.065) and alone == pytest.approx(1.25 * 0.306)
    assert later_thresholds([], (0.05, 0.2987), margin=1.25) == (0.05, 0.2987)
    low = dict(row, best_gated_improvement=0.01, best_alone_improvement=0.02)
    assert later_thresholds([low], (0.05, 0.2987), margin=1.25) == (0.05, 0.2987)


def test_an_extended_later_calibration_diagnoses_from_the_next_seed_and_calibrates_on_old_and_new_runs(
        tmp_path, monkeypatch, capsys):
    """calibrate_chamber --later N --extend: N records after the committed ``later_seeds``, the old runs kept,
    the thresholds the rule on all of them; a file without later runs is refused, naming the field, unchanged."""
    import json

    from verify.diagnose import calibrate_chamber as cc

    first = {"heldout_improvement": 0.05, "heldout_improvement_alone": 0.30, "unexplained_chi2": 3.0}
    old_row = {"seed": 60003, "effect": "air_leak", "first": "air_leak", "best_family": "x",
               "best_improvement": 0.1, "best_gated_family": None, "best_gated_improvement": 0.0,
               "best_alone_family": "x", "best_alone_improvement": 0.1}
    new_row = dict(old_row, seed=60031, best_gated_family="sensor_lag[w_mm]", best_gated_improvement=0.08)
    (tmp_path / "chamber.json").write_text(json.dumps(dict(
        first, how="h", later_runs=[old_row], later_seeds=[[60000, 60029]], later_diagnosed_at=[[0.04, 0.25]],
        later_duration_s=60.0, seconds_later=10.0)))
    asked = []

    def fake(n, duration_s, thr, seed0):
        asked.append((n, duration_s, seed0))
        return [new_row]

    monkeypatch.setattr(cc, "THRESHOLD_DIR", tmp_path)
    monkeypatch.setattr(cc, "later_statistics", fake)
    assert cc.main(["--later", "5", "--extend", "--duration", "60"]) == 0
    j = json.loads((tmp_path / "chamber.json").read_text())
    assert asked == [(5, 60.0, 60030)]
    assert j["later_runs"] == [old_row, new_row] and j["later_seeds"] == [[60000, 60029], [60030, 60034]]
    assert j["later_diagnosed_at"] == [[0.04, 0.25], [0.05, 0.30]]  # each range's first-step thresholds, stated
    assert "(60000-60029 at 4.00 % and 25.00 %; 60030-60034 at 5.00 % and 30.00 %)" in j["how_later"]
    assert j["heldout_improvement_later"] == pytest.approx(1.25 * 0.08)  # the new run's gated name sets it
    assert j["heldout_improvement_alone_later"] == pytest.approx(0.30)   # 1.25 x 0.1 is below the first step's
    assert "35 synthetic bench recordings of 60 s with one effect (verify.synth seeds 60000-60029, 60030-60034" \
        in j["how_later"] and j["seconds_later"] >= 10.0
    # nothing to extend: exit 2 naming the file and field, the file as it was
    (tmp_path / "chamber.json").write_text(json.dumps(dict(first, how="h")))
    before = (tmp_path / "chamber.json").read_bytes()
    assert cc.main(["--later", "5", "--extend"]) == 2
    err = capsys.readouterr().err
    assert "chamber.json" in err and "field 'later_seeds'" in err and "nothing to extend" in err
    assert (tmp_path / "chamber.json").read_bytes() == before and len(asked) == 1


def test_an_extended_first_step_calibration_keeps_the_later_runs_and_sets_their_thresholds_on_its_floor(
        tmp_path, monkeypatch, capsys):
    """calibrate_chamber --n N --extend: N no-effect records after ``null_seeds``, the thresholds the rule on old
    and new runs; the later steps' runs are kept and their thresholds set again, the new first step's the floor."""
    import json

    from verify.diagnose import calibrate_chamber as cc

    def null(seed, gated, alone, raw_low=None):
        return {"seed": seed, "best_family": "x", "best_improvement": alone, "best_gated_family": "y" if gated else None,
                "best_gated_improvement": gated, "best_alone_family": "x", "best_alone_improvement": alone,
                "chi2_nominal": 20.0, "chi2_final_profiled": 1.5,
                "best_raw_evidence_family": None if raw_low is None else "z", "best_raw_evidence_lower_bound": raw_low}

    later_run = {"seed": 60001, "effect": "gas_polytropic", "first": "gas_polytropic", "best_family": "g",
                 "best_improvement": 0.2718, "best_gated_family": "h", "best_gated_improvement": 0.045,
                 "best_alone_family": "g", "best_alone_improvement": 0.2718}
    later = {"heldout_improvement_later": 0.05625, "heldout_improvement_alone_later": 0.33975, "how_later": "l",
             "later_runs": [later_run], "later_seeds": [[60000, 60029]], "later_diagnosed_at": [[0.05, 0.29875]],
             "later_duration_s": 60.0, "seconds_later": 5.0}
    old = dict(nominal="chamber", heldout_improvement=0.05, heldout_improvement_alone=1.25 * 0.239,
               unexplained_chi2=3.0, how="h", null_runs=[null(5000, 0.0, 0.239)], null_seeds=[[5000, 5015]],
               null_duration_s=60.0, seconds=100.0, **later)
    monkeypatch.setattr(cc, "THRESHOLD_DIR", tmp_path)
    asked = []
    for new_run, moved in ((null(5016, 0.0, 0.20), False), (null(5016, 0.08, 0.20, raw_low=0.06), True)):
        (tmp_path / "chamber.json").write_text(json.dumps(old))
        monkeypatch.setattr(cc, "null_statistics", lambda n, d, seed0, r=new_run: asked.append(seed0) or [r])
        assert cc.main(["--n", "30", "--extend", "--duration", "60"]) == 0
        j = json.loads((tmp_path / "chamber.json").read_text())
        assert j["null_seeds"] == [[5000, 5015], [5016, 5045]] and [r["seed"] for r in j["null_runs"]] == [5000, 5016]
        assert j["how"].startswith("46 synthetic bench recordings of 60 s without any effect (verify.synth seeds "
                                   "5000-5015, 5016-5045:")
        assert j["heldout_improvement"] == pytest.approx(1.25 * 0.08 if moved else 0.05)
        assert j["raw_evidence_lower_bound"] == pytest.approx(1.25 * 0.06 if moved else 0.05)  # floored at 5 %
        assert ("+6.00 % (z, seed 5016; 1 of 2 records" if moved else "none (no family of the 2 records") \
            in j["how_raw_evidence"]
        # the later runs kept as they were, their thresholds set again with the first step's as the floor
        assert all(j[k] == later[k] for k in ("later_runs", "later_seeds", "later_diagnosed_at", "seconds_later"))
        assert j["heldout_improvement_later"] == pytest.approx(1.25 * 0.08 if moved else 1.25 * 0.045)
        assert j["heldout_improvement_alone_later"] == pytest.approx(1.25 * 0.2718)
        assert j["how_later"].startswith("30 synthetic bench recordings of 60 s with one effect (verify.synth "
                                         "seeds 60000-60029, the families in turn), diagnosed with the first "
                                         "step's thresholds of their day (60000-60029 at 5.00 % and 29.88 %)")
    assert asked == [5016, 5016]
    # later runs whose file does not say what they were run at are dropped, and the text says so
    (tmp_path / "chamber.json").write_text(json.dumps({k: v for k, v in old.items() if k != "later_diagnosed_at"}))
    assert cc.main(["--n", "30", "--extend", "--duration", "60"]) == 0
    j = json.loads((tmp_path / "chamber.json").read_text())
    assert "later_runs" not in j and "The later steps' thresholds were dropped" in j["how"]
    # records of another length are not one calibration: refused, naming the field, the file as it was
    before = (tmp_path / "chamber.json").read_bytes()
    assert cc.main(["--n", "30", "--extend", "--duration", "30"]) == 2
    assert "field 'null_duration_s'" in capsys.readouterr().err
    assert (tmp_path / "chamber.json").read_bytes() == before and len(asked) == 3
    # runs calibrated before the raw-evidence route lack its statistic: refused, saying how to add it
    (tmp_path / "chamber.json").write_text(json.dumps(dict(old, null_runs=[
        {k: v for k, v in old["null_runs"][0].items() if not k.startswith("best_raw_evidence")}])))
    before = (tmp_path / "chamber.json").read_bytes()
    assert cc.main(["--n", "30", "--extend", "--duration", "60"]) == 2
    err = capsys.readouterr().err
    assert "field 'null_runs'" in err and "first seed 5000" in err and "--raw-evidence LOG" in err
    assert (tmp_path / "chamber.json").read_bytes() == before


def test_the_raw_evidence_threshold_is_calibrated_on_the_committed_null_runs_rankings(tmp_path, monkeypatch, capsys):
    """calibrate_chamber --raw-evidence LOG: each null run's ranking is read from LOG and must give back the run's
    committed statistics; its raw-evidence statistic is added and the threshold set on them, the rest of the
    file as it was. A run without a ranking, or one whose ranking gives other statistics, is refused, naming the
    log, the field and the value, and the file is left as it was."""
    import json

    from verify.diagnose import calibrate_chamber as cc
    from verify.diagnose.null_runs import best_of

    rankings = {5000: [_null_ranking_row("a", 4.0, 1.0, +2.0), _null_ranking_row("b", 2.0, 30.0, -15.0, se_pct=5.0)],
                5001: [_null_ranking_row("c", 6.0, 0.5, -3.0)]}
    runs = [dict(seed=s, **{k: v for k, v in best_of(r).items() if not k.startswith("best_raw_evidence")},
                 chi2_nominal=3.0, chi2_final_profiled=1.2) for s, r in rankings.items()]
    old = {"nominal": "chamber", "heldout_improvement": 0.075, "heldout_improvement_alone": 0.05,
           "unexplained_chi2": 2.4, "how": "h", "null_runs": runs, "later_runs": ["kept"]}
    log = tmp_path / "rankings.jsonl"

    def write_log(rows):
        log.write_text("".join(json.dumps({"effect": "none", "seed": s, "named": "none", "correct": True,
                                           "size_rel_noise": 0.0, "param_ok": None, "ranking": r}) + "\n"
                               for s, r in rows.items()))

    monkeypatch.setattr(cc, "THRESHOLD_DIR", tmp_path)
    (tmp_path / "chamber.json").write_text(json.dumps(old))
    write_log(rankings)
    assert cc.main(["--raw-evidence", str(log)]) == 0
    j = json.loads((tmp_path / "chamber.json").read_text())
    assert j["null_runs"][0]["best_raw_evidence_family"] == "b" and j["null_runs"][1]["best_raw_evidence_family"] == "c"
    assert j["null_runs"][0]["best_raw_evidence_lower_bound"] == pytest.approx((30.0 - 1.96 * 5.0) / 100)
    assert j["null_runs"][1]["best_raw_evidence_lower_bound"] == pytest.approx((0.5 - 1.96 * 0.5) / 100)
    assert j["raw_evidence_lower_bound"] == pytest.approx(1.25 * 0.202)
    assert "+20.20 % (b, seed 5000; 2 of 2 records had such a family)" in capsys.readouterr().out
    assert {k: v for k, v in j.items() if k not in ("null_runs", "raw_evidence_lower_bound", "how_raw_evidence")} \
        == {k: v for k, v in old.items() if k != "null_runs"}
    for rows, field in (({5000: rankings[5000]}, "seed"),
                        ({**rankings, 5001: [_null_ranking_row("d", 6.0, 0.5, -3.0)]}, "best_family")):
        (tmp_path / "chamber.json").write_text(json.dumps(old))
        before = (tmp_path / "chamber.json").read_bytes()
        write_log(rows)
        assert cc.main(["--raw-evidence", str(log)]) == 2
        err = capsys.readouterr().err
        assert str(log) in err and f"field '{field}'" in err, err
        assert (tmp_path / "chamber.json").read_bytes() == before
    assert cc.main(["--raw-evidence", str(tmp_path / "missing.jsonl")]) == 2
    assert "missing.jsonl" in capsys.readouterr().err


def test_the_forward_search_judges_each_later_step_on_the_later_thresholds():
    """Engine wiring of thresholds_at: the first step names a planted series resistance on the first step's
    thresholds; every second-step row is judged on the later ones. Shut (infinite), nothing more is named;
    open (-inf: only the raw test and the veto are left), each second-step row is significant exactly when
    its raw held-out test passes, which on this record differs from what the first step's thresholds say."""
    from verify.diagnose.engine import passes_naming_tests, passes_raw_test

    rec, _ = make_recording("series_resistance", 42, duration_s=40.0, size_over_noise=3.0)
    data = NOM.prepare(rec)
    first = {"heldout_improvement": 0.05, "unexplained_chi2": np.inf}
    shut = Engine(NOM, data, threshold=dict(first, heldout_improvement_later=np.inf,
                                            heldout_improvement_alone_later=np.inf)).run()
    assert shut.effects == ["series_resistance"] and shut.steps[1]["added"] is None
    assert not any(r["significant"] for r in shut.steps[1]["ranking"])
    from verify.diagnose.report_page import fragment

    assert ("At the forward search's later steps: above infinity (shut), and infinity (shut) for the held-out test "
            "alone.") in fragment(shut, "")
    opened = Engine(NOM, data, threshold=dict(first, heldout_improvement_later=-np.inf,
                                              heldout_improvement_alone_later=-np.inf)).run()
    assert opened.effect == "series_resistance"
    rows = opened.steps[1]["ranking"]
    assert rows and opened.steps[0]["ranking"][0]["key"] == "series_resistance"

    def judged(r, gated, alone):
        return passes_naming_tests(r["heldout_improvement_pct"] / 100, r["heldout_improvement_raw_pct"] / 100,
                                   r["delta_bic"], gated, (r.get("side_evidence") or {}).get("verdict"),
                                   r["heldout_improvement_raw_se_pct"] / 100, threshold_alone=alone)

    sig = [r["significant"] for r in rows]
    assert sig == [judged(r, -np.inf, -np.inf) for r in rows]
    assert any(sig) and sig != [judged(r, 0.05, np.inf) for r in rows]  # the two are told apart here
    assert all(r["significant"] == passes_raw_test(r["heldout_improvement_raw_pct"], r["heldout_improvement_raw_se_pct"])
               for r in rows if "side_evidence" not in r)


def test_the_committed_no_effect_rankings_give_back_every_chamber_null_run_of_the_threshold_file():
    """data/benchmarks/chamber_null_rankings.jsonl: the threshold's no-effect records diagnosed again with their
    whole first-step rankings logged (session 21). Each gives back its run's statistics in thresholds/chamber.json,
    so the committed thresholds are what the engine computes now, and a new naming test can be calibrated on
    these rankings without diagnosing the records again."""
    import json

    from verify.benchmarks.diagnose_chamber import read_log
    from verify.diagnose.engine import THRESHOLD_DIR, naming_route
    from verify.diagnose.null_runs import best_of

    thr = json.loads((THRESHOLD_DIR / "chamber.json").read_text())
    runs = {r["seed"]: r for r in thr["null_runs"]}
    rows = read_log(ROOT / "data" / "benchmarks" / "chamber_null_rankings.jsonl")
    assert sorted(r["seed"] for r in rows) == sorted(runs)
    for r in rows:
        assert r["effect"] == "none" and r["duration_s"] == 60.0
        got, want = best_of(r["ranking"]), runs[r["seed"]]
        for k in ("best_family", "best_gated_family", "best_alone_family"):
            assert got[k] == want[k], (r["seed"], k)
        for k in ("best_improvement", "best_gated_improvement", "best_alone_improvement"):  # logged to 4 figures
            assert got[k] == pytest.approx(want[k], rel=1e-3, abs=1e-6), (r["seed"], k)
        # the raw-evidence statistic the threshold file keeps is these rankings' (calibrate_chamber --raw-evidence)
        assert (got["best_raw_evidence_family"], got["best_raw_evidence_lower_bound"]) == (
            want["best_raw_evidence_family"], want["best_raw_evidence_lower_bound"]), r["seed"]
        # and at the committed thresholds no test names anything on them, the raw evidence included
        assert r["named"] == "none" and not any(
            naming_route(x["heldout_improvement_pct"] / 100, x["heldout_improvement_raw_pct"] / 100, x["delta_bic"],
                         thr["heldout_improvement"], (x.get("side_evidence") or {}).get("verdict"),
                         x["heldout_improvement_raw_se_pct"] / 100, thr["heldout_improvement_alone"],
                         thr["raw_evidence_lower_bound"]) for x in r["ranking"]), r["seed"]
