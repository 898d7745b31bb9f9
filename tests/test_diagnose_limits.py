"""The 95 % bounds a diagnosis states on the families it does not name (verify.diagnose.limits), and the
benchmark that holds them against the truth (verify.benchmarks.chamber_limits).

Truths come from synth_lumped (its own integrator) and from hand-set fits, never from the engine's output."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import pytest

from verify.benchmarks import chamber_limits
from verify.diagnose.base import Param
from verify.diagnose.engine import Engine
from verify.diagnose.limits import Z_ONE_SIDED_95, Z_TWO_SIDED_95, bound_95, family_bounds, holds
from verify.diagnose.nominal.windkessel import Windkessel2
from verify.diagnose.report_page import fragment
from verify.diagnose.synth_lumped import make_recording

SIGNED = Param("gain", "1", 0.0, -0.3, 0.3)
POSITIVE = Param("R_lin_Pa_s_per_m3", "Pa s/m^3", 1e6, 0.0, 1e9)
ABOVE_ZERO = Param("L_Pa_s2_per_m3", "Pa s^2/m^3", 3e6, 1e6, 2e8)


def test_a_sign_fixed_parameter_gets_a_one_sided_limit_and_any_other_a_two_sided_interval():
    b = bound_95(2e6, 1e6, POSITIVE)
    assert b["one_sided"] and b["lower_95"] == 0.0
    assert b["upper_95"] == pytest.approx(2e6 + 1.6449e6, rel=1e-4)
    neg = bound_95(-3e6, 1e6, POSITIVE)  # a fit below the physical range: the limit starts at the range's edge
    assert neg["upper_95"] == pytest.approx(Z_ONE_SIDED_95 * 1e6)
    assert bound_95(1e7, 1e6, ABOVE_ZERO)["lower_95"] == 1e6
    s = bound_95(0.01, 0.005, SIGNED)
    assert not s["one_sided"]
    assert (s["lower_95"], s["upper_95"]) == pytest.approx((0.01 - 0.0098, 0.01 + 0.0098), rel=1e-3)
    named = bound_95(2e6, 1e6, POSITIVE, two_sided=True)  # a named effect: its size, not a limit
    assert not named["one_sided"] and named["lower_95"] == pytest.approx(2e6 - Z_TWO_SIDED_95 * 1e6)


def test_bounds_are_clipped_to_the_range_and_a_singular_fit_states_none():
    assert bound_95(0.29, 0.1, SIGNED)["upper_95"] == 0.3
    assert bound_95(-0.29, 0.1, SIGNED)["lower_95"] == -0.3
    assert bound_95(9e8, 1e9, POSITIVE)["upper_95"] == 1e9
    for sigma in (None, math.nan, math.inf):
        b = bound_95(1e6, sigma, POSITIVE)
        assert b["lower_95"] is None and b["upper_95"] is None and holds(b, 1e6) is None


def test_holds_is_inclusive_of_the_bound_and_false_outside():
    b = bound_95(0.0, 0.01, SIGNED)
    assert holds(b, b["upper_95"]) and holds(b, b["lower_95"]) and holds(b, 0.0)
    assert holds(b, 0.03) is False and holds(b, -0.03) is False


def test_a_family_s_row_bounds_its_effect_parameters_and_leaves_its_nuisance_out():
    names = ["C", "sensor_gain_offset[p].gain", "sensor_gain_offset[p].offset", "other.gain"]
    params = [Param("C", "1", 1, 0, 2), SIGNED, Param("offset", "mmHg", 0, -30, 30), SIGNED]
    theta = dict(zip(names, [1.0, 0.02, 1.5, 0.1]))
    sigma = dict(zip(names, [0.1, 0.01, 0.5, 0.01]))
    row = family_bounds("sensor_gain_offset[p]", "sensor_gain_offset", "p", 2, names, params, theta, sigma, ("gain",))
    assert row["step"] == 2 and row["variant"] == "p"
    assert list(row["parameters"]) == ["gain"]
    assert row["parameters"]["gain"]["value"] == 0.02
    every = family_bounds("sensor_gain_offset[p]", "sensor_gain_offset", "p", 1, names, params, theta, sigma, ())
    assert list(every["parameters"]) == ["gain", "offset"]


def test_a_diagnosis_bounds_every_family_it_does_not_name_and_none_it_names():
    nom = Windkessel2()
    rec, truth = make_recording("series_resistance", 42, duration_s=40.0, size_over_noise=3.0)
    eng = Engine(nom, nom.prepare(rec))
    d = eng.run()
    assert d.effect == "series_resistance"
    keys = {b["key"] for b in d.limits}
    assert "series_resistance" not in keys
    tied = {k for al in d.aliases for k in al["indistinguishable_from"]}
    assert keys == {a.key for a in eng.candidates} - {"series_resistance"} - tied
    ranked = {r["key"]: r for r in d.ranking if r.get("applicable", True)}
    for b in d.limits:
        assert b["step"] in (1, 2)
        for name, v in b["parameters"].items():
            assert v["lower_95"] <= v["upper_95"]
            if b["step"] == 1:  # a step-1 bound is the ranking's own fit
                assert v["value"] == ranked[b["key"]]["parameters"][name]["value"]
    out = json.loads(json.dumps(d.to_json()))
    assert out["limits"] == json.loads(json.dumps(d.limits))
    html = fragment(d, "")
    assert "95 % bounds on the families not named" in html and "orifice_law" in html.split("95 % bounds")[1]


def test_a_clean_recording_bounds_a_family_it_would_name_when_planted_well_above_the_bound():
    nom = Windkessel2()
    clean, _ = make_recording(None, 5, duration_s=40.0)
    d0 = Engine(nom, nom.prepare(clean)).run()
    assert d0.effect == "none"
    lim = next(b for b in d0.limits if b["key"] == "series_resistance")["parameters"]["Zc_mmHg_s_per_mL"]
    planted, truth = make_recording("series_resistance", 5, duration_s=40.0, size_over_noise=3.0)
    assert truth.effect_params["Zc_mmHg_s_per_mL"] > 3 * lim["upper_95"]  # the premise: far outside the bound
    d1 = Engine(nom, nom.prepare(planted)).run()
    assert d1.effect == "series_resistance"


def _diag(named: list[str], final: dict, limits: list[dict]) -> SimpleNamespace:
    return SimpleNamespace(parameters={"named_keys": named, "final": final}, limits=limits)


def _bound_row(key: str, name: str, value: float, sigma: float, p: Param, step: int = 1) -> dict:
    return {"key": key, "family": key.split("[")[0], "variant": "", "step": step,
            "parameters": {name: bound_95(value, sigma, p)}}


def test_the_limits_benchmark_judges_a_named_interval_a_bound_a_tie_and_a_no_effect_record(monkeypatch):
    monkeypatch.setattr(chamber_limits, "_param", lambda nominal, data, key, name: POSITIVE)
    truth = {"effect": "orifice_law", "parameters": {"R_lin_Pa_s_per_m3": 2e6}}
    named = chamber_limits.statement(_diag(["orifice_law"], {"orifice_law.R_lin_Pa_s_per_m3": {
        "value": 2.5e6, "sigma": 0.2e6}}, []), truth, None, None)
    assert named["kind"] == "named" and named["holds"] is False  # 2e6 is 2.5 sigma below 2.5e6
    assert not named["one_sided"]
    missed = chamber_limits.statement(_diag([], {}, [_bound_row("orifice_law", "R_lin_Pa_s_per_m3", 1e6, 1e6,
                                                                POSITIVE, step=1)]), truth, None, None)
    assert missed["kind"] == "bound_step1" and missed["holds"] is True
    later = chamber_limits.statement(_diag(["series_resistance", "orifice_law"], {"orifice_law.R_lin_Pa_s_per_m3": {
        "value": 2.1e6, "sigma": 0.2e6}}, []), truth, None, None)
    assert later["kind"] == "named_later" and later["holds"] is True
    tied = chamber_limits.statement(_diag(["series_resistance"], {}, []), truth, None, None)
    assert tied["kind"] == "tied_with_named" and tied["holds"] is None
    none = chamber_limits.statement(_diag([], {}, [_bound_row("a", "gain", 0.05, 0.01, SIGNED),
                                                   _bound_row("b", "gain", 0.0, 0.01, SIGNED),
                                                   _bound_row("c", "R", 5.0, 1.0, POSITIVE)]),
                                    {"effect": "none", "parameters": {}}, None, None)
    assert none == {"kind": "none", "two_sided": 2, "hold_zero": 1, "miss_zero": ["a.gain"]}
    rows = [dict(effect="orifice_law", seed=1, reproduced=True, statement=named),
            dict(effect="orifice_law", seed=2, reproduced=False, statement=missed),
            dict(effect="orifice_law", seed=3, reproduced=True, statement=tied),
            dict(effect="orifice_law", seed=5, reproduced=True, statement=later),
            dict(effect="none", seed=4, reproduced=True, statement=none)]
    s = chamber_limits.score(rows)
    assert s["reproduced"] == 4
    assert s["named_interval"] == {"held": 1, "of": 2, "failed": ["orifice_law 1"]}
    assert s["bound_not_named"] == {"held": 1, "of": 1, "failed": []}
    assert s["no_bound"] == ["orifice_law 3 (tied_with_named)"]
    assert s["none_two_sided_hold_zero"] == {"held": 1, "of": 2, "failed": ["a.gain"]}


def test_the_limits_benchmark_takes_the_misses_only_when_asked():
    rows = [dict(effect="a", named="a"), dict(effect="a", named="none"), dict(effect="none", named="b")]
    assert chamber_limits.select(rows, misses=True) == [rows[1]]
    assert chamber_limits.select(rows, misses=False) == rows


def test_the_limits_benchmark_names_a_bad_log_line_and_exits_2(tmp_path, capsys):
    bad = tmp_path / "limits.jsonl"
    bad.write_text('{"effect": "none", "seed": 1, "named": "none", "statement": {}}\n{not json\n')
    assert chamber_limits.main([str(bad), "--score"]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "2" in err


def test_the_page_states_each_bound_as_a_limit_or_an_interval_and_warns_where_structure_is_unexplained():
    from verify.diagnose.report_page import _limits_table

    limits = [_bound_row("orifice_law", "R_lin", 1e6, 1e6, POSITIVE, step=2), _bound_row("g[w]", "gain", 0.0, 0.01,
                                                                                        SIGNED)]
    html = _limits_table(limits, 2, unexplained=False)
    assert "below 2.645e+06" in html and "-0.0196 to 0.0196" in html
    assert "from step 2, on top of the named families" in html and "may be too narrow" not in html
    assert "may be too narrow" in _limits_table(limits, 1, unexplained=True)


def test_the_committed_bounds_log_agrees_with_its_numbers_its_meta_and_the_committed_first_names():
    from verify.benchmarks.diagnose_chamber import read_log

    rows = read_log(chamber_limits.SAMPLES["chamber"].parent / "chamber_limits.jsonl")
    meta = json.loads((chamber_limits.SAMPLES["chamber"].parent / "chamber_limits.json").read_text())
    assert chamber_limits.score(rows) == meta["score"]
    logged = {(r["effect"], r["seed"]): r["named"] for p in chamber_limits.SAMPLES.values() for r in read_log(p)}
    for r in rows:
        assert logged[(r["effect"], r["seed"])] == r["named_logged"] == r["named"], r["seed"]
        s = r["statement"]
        if s["kind"].startswith(("named", "bound_")):
            assert s["holds"] == (s["lower_95"] <= s["true"] <= s["upper_95"]), r["seed"]
            z = Z_TWO_SIDED_95 if not s["one_sided"] else Z_ONE_SIDED_95
            if s["kind"].startswith("named"):  # a two-sided interval, unclipped at these sizes
                assert s["upper_95"] == pytest.approx(s["value"] + z * s["sigma"], rel=1e-9), r["seed"]
