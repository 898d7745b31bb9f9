"""verify.benchmarks.chamber_tie_rules and engine.pick_among_tied: the engine's tie rule, re-applied to the
logged rankings, gives back every committed name; another rule changes only tied cases."""

from __future__ import annotations

import pytest

from tests.bench_rows import answering_none, bench_row
from verify.benchmarks import chamber_tie_rules as tr
from verify.diagnose.engine import BIC_DECISIVE, pick_among_tied


def _cand(key, d_bic, aliases=(), significant=True, verdict=None, **par):
    c = {"key": key, "delta_bic": d_bic, "aliases": list(aliases), "significant": significant, "parameters": par}
    if verdict:
        c["side_evidence"] = {"verdict": verdict, "what": "the command"}
    return c


def test_the_engine_rule_gives_back_every_committed_first_name():
    from verify.benchmarks.diagnose_chamber import read_log

    def has_tie(r):
        sig = [x for x in r["ranking"] if x["significant"]]
        return bool(sig) and any(k in {x["key"] for x in sig} for k in sig[0]["aliases"])

    # the benchmark's rows and the replicate's (chamber_replicate, on fresh seeds)
    from verify.benchmarks.chamber_replicate import COMMITTED as REPLICATE

    rows = read_log(tr.COMMITTED) + read_log(REPLICATE)
    assert sum(map(has_tie, rows)) >= 10  # the check covers ties, not only clear winners
    for r in rows:
        assert tr.rescored(r, "engine") is r, (r["effect"], r["seed"])
        key = tr.first_key(r, "engine")
        assert (key.split("[")[0] if key else r["named"]) == r["named"]


def test_every_committed_first_step_ranking_is_judged_on_the_committed_thresholds():
    """Each logged candidate's ``significant`` is the naming tests (``engine.passes_naming_tests``) at the
    first step's thresholds of thresholds/chamber.json: a recalibration that moves them leaves no committed row
    holding a decision the engine no longer makes (session 20 re-ran the seven that did, session 22 the four the
    raw-evidence route changed, session 23 the three its BIC-free form changed)."""
    from verify.benchmarks.chamber_replicate import SAMPLE_LOGS
    from verify.benchmarks.diagnose_chamber import read_log
    from verify.diagnose.engine import load_threshold, passes_naming_tests
    from verify.diagnose.nominal.chamber import Chamber

    thr = load_threshold(Chamber())
    gated, alone = 100 * thr["heldout_improvement"], 100 * thr["heldout_improvement_alone"]
    raw = 100 * thr["raw_evidence_lower_bound"]  # a first-step test (session 22)
    assert thr["calibrated"] and gated > 5.0  # session 20's 46-record calibration, above the 5 % floor
    assert SAMPLE_LOGS["chamber"] == tr.COMMITTED
    rows = [r for p in SAMPLE_LOGS.values() for r in read_log(p)]
    assert len(rows) == 85 + 35 + 20 + 35 * 8  # the benchmark and ten replicates, no-effect cases included
    near = raw_named = raw_named_without_bic = 0
    for r in rows:
        for x in r["ranking"]:
            ok = passes_naming_tests(x["heldout_improvement_pct"], x["heldout_improvement_raw_pct"], x["delta_bic"],
                                     gated, (x.get("side_evidence") or {}).get("verdict"),
                                     x.get("heldout_improvement_raw_se_pct", 0.0), alone, raw)
            assert ok == x["significant"], (r["effect"], r["seed"], x["key"])
            raw_named += bool(x.get("named_on_raw_evidence"))
            raw_named_without_bic += bool(x.get("named_on_raw_evidence")) and x["delta_bic"] > 0
            near += 5.0 < x["heldout_improvement_pct"] <= gated and x["delta_bic"] < 0
    assert near >= 5  # rows the threshold's move decides are among them, so the check can tell the two apart
    assert raw_named >= 6  # and rows only the raw evidence lets through (802, 41200, 51200, 51301 re-run for it)
    assert raw_named_without_bic >= 3  # some of them whatever the BIC (701, 6100, 1504 re-run in session 23)


def test_pick_among_tied_engine_rule_bic_decisive_then_effects_order_lowest_bic_and_support():
    cmp = {"sensor_lag[p_air_mmHg]": _cand("sensor_lag[p_air_mmHg]", -21.0),
           "channel_skew[p_air_mmHg]": _cand("channel_skew[p_air_mmHg]", -20.0),
           "membrane_viscoelasticity": _cand("membrane_viscoelasticity", -18.0)}
    tied = list(cmp)
    pick, others, why = pick_among_tied(tied, cmp)
    assert pick == "membrane_viscoelasticity" and "effects.md order" in why  # first in effects.md, BIC not decisive
    assert others == ["sensor_lag[p_air_mmHg]", "channel_skew[p_air_mmHg]"]
    cmp["membrane_viscoelasticity"]["delta_bic"] = -21.0 + BIC_DECISIVE + 0.1  # now decisively worse
    assert pick_among_tied(tied, cmp)[0] == "sensor_lag[p_air_mmHg]"
    assert pick_among_tied(tied, cmp, "lowest_bic")[:2] == (
        "sensor_lag[p_air_mmHg]", ["channel_skew[p_air_mmHg]", "membrane_viscoelasticity"])
    cmp["channel_skew[p_air_mmHg]"]["side_evidence"] = {"verdict": "supported", "what": "the command"}
    for rule in ("engine", "lowest_bic"):  # independent evidence decides under either rule
        pick, _, why = pick_among_tied(tied, cmp, rule)
        assert pick == "channel_skew[p_air_mmHg]" and "(the command)" in why
    with pytest.raises(ValueError):
        pick_among_tied(tied, {k: _cand(k, -1.0) for k in tied}, "coin")


def test_another_rule_changes_only_a_tied_first_name_and_judges_its_parameter():
    ranking = [_cand("membrane_viscoelasticity", -18.0, ["sensor_lag[p_air_mmHg]"], R_v=1.0),
               _cand("sensor_lag[p_air_mmHg]", -21.0, ["membrane_viscoelasticity"], tau_s=6.3e-4),
               _cand("air_leak", -30.0, significant=False)]
    row = bench_row("sensor_lag", 6701, "membrane_viscoelasticity", ranking=ranking,
                    truth_parameters={"channel": "p_air_mmHg", "tau_s": 6.0e-4})
    assert tr.rescored(row, "engine") is row
    new = tr.rescored(row, "lowest_bic")
    assert (new["named"], new["correct"], new["param_ok"]) == ("sensor_lag", True, True)
    alone = bench_row("air_leak", 1, "none", ranking=[_cand("air_leak", -30.0, significant=False)])
    assert tr.rescored(alone, "lowest_bic") is alone  # nothing significant: the row's verdict stands


def test_fresh_cases_are_new_seeds_of_the_tying_families_and_a_run_resumes_its_log(tmp_path, monkeypatch):
    import json

    import verify.diagnose.bench_cases as bench_cases

    ran = []

    monkeypatch.setattr(bench_cases, "run_cases", answering_none(ran))
    out = tmp_path / "fresh.jsonl"
    out.write_text(json.dumps(bench_row("sensor_lag", tr.FRESH_SEED0, duration_s=60.0)) + "\n")
    rows = tr.fresh_rows(str(out), tr.fresh_cases(n_per_family=1))
    assert ran == [(f, tr.FRESH_SEED0 + 100 * i) for i, f in enumerate(tr.TIE_FAMILIES)][1:]
    assert sorted((r["effect"], r["seed"]) for r in rows) == sorted(
        (f, tr.FRESH_SEED0 + 100 * i) for i, f in enumerate(tr.TIE_FAMILIES))
    assert len(out.read_text().splitlines()) == len(tr.TIE_FAMILIES)  # the new rows appended, none rewritten
    assert all(seed >= tr.FRESH_SEED0 > 8600 for _, seed in ran)  # above every benchmark seed


def test_the_w_gain_check_s_committed_rows_are_its_cases_its_gains_on_w_and_its_seeds_kept_from_replicates():
    """The committed gain-on-w / trapped_air check holds exactly W_GAIN_CASES, each gain planted on w_mm, the
    engine rule gives back every one of its names, and no replicate origin may draw its seeds."""
    from verify.benchmarks.chamber_replicate import ORIGINS, seeds_in_use
    from verify.benchmarks.diagnose_chamber import read_log

    rows = read_log(tr.ROOT / "data" / "benchmarks" / "chamber_tie_w_gain.jsonl")
    assert sorted((r["effect"], r["seed"]) for r in rows) == sorted(tr.W_GAIN_CASES)
    assert all(r["truth_parameters"]["channel"] == "w_mm" for r in rows if r["effect"] == "sensor_gain_offset")
    assert all(tr.rescored(r, "engine") is r for r in rows)
    for origin in ORIGINS:
        assert {s for _, s in tr.W_GAIN_CASES} <= seeds_in_use(origin)


def test_w_gain_runs_its_cases_into_out(tmp_path, monkeypatch, capsys):
    import json

    import verify.diagnose.bench_cases as bench_cases

    ran = []
    monkeypatch.setattr(bench_cases, "run_cases", answering_none(ran))
    out = tmp_path / "w.jsonl"
    assert tr.main(["--w-gain", str(out), "--rule", "engine"]) == 0
    assert sorted(ran) == sorted(tr.W_GAIN_CASES) and len(out.read_text().splitlines()) == len(tr.W_GAIN_CASES)
    assert json.loads(capsys.readouterr().out)["rule"] == "engine"
