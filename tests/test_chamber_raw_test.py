"""verify.benchmarks.chamber_raw_test: the first names without the gated test's raw condition, from the logged
rankings. Only a candidate the raw test alone stopped is let through, and the engine's own order and tie rule
then name."""

from __future__ import annotations

import pytest

from tests.bench_rows import bench_row
from verify.benchmarks import chamber_raw_test as rt

GATED = 7.7  # % (the committed threshold's size; the tests pass their own)


def _c(key, imp, raw, se, d_bic, significant, aliases=(), verdict=None, **par):
    c = {"key": key, "heldout_improvement_pct": imp, "heldout_improvement_raw_pct": raw,
         "heldout_improvement_raw_se_pct": se, "delta_bic": d_bic, "significant": significant,
         "aliases": list(aliases), "parameters": par}
    if verdict:
        c["side_evidence"] = {"verdict": verdict}
    return c


def _row(first: dict) -> dict:
    # the planted membrane_viscoelasticity above a gated channel_skew, as on 91701
    return bench_row("membrane_viscoelasticity", 91701, "channel_skew", truth_parameters={"R_v_Pa_s_per_m3": 1.27e5},
                     ranking=[
        first, _c("channel_skew[p_air_mmHg]", 72.0, 8.6, 4.2, -11.0, True)])


def test_only_a_candidate_the_raw_test_alone_stopped_is_let_through():
    worse = _c("membrane_viscoelasticity", 85.0, -135.0, 21.6, -47.0, False,  # 6.2 standard errors worse
               R_v_Pa_s_per_m3=1.38e5)
    assert rt.vetoed(worse, GATED)
    new, changed = rt.rescore([_row(worse)], GATED)
    assert new[0]["named"] == "membrane_viscoelasticity" and new[0]["correct"] and new[0]["param_ok"]  # 9 % off
    assert changed == [{"effect": "membrane_viscoelasticity", "seed": 91701, "was": "channel_skew",
                        "now": "membrane_viscoelasticity", "right": True}]
    # relaxed only within --max-z standard errors: at 6.2 it stays out below 7
    assert rt.rescore([_row(worse)], GATED, max_z=6.0)[1] == []
    assert rt.rescore([_row(worse)], GATED, max_z=7.0)[1] != []
    # what another test stopped stays stopped: the threshold, the BIC, a contradiction
    for other in (dict(worse, heldout_improvement_pct=GATED - 0.1), dict(worse, delta_bic=+1.0),
                  dict(worse, side_evidence={"verdict": "contradicted"})):
        assert not rt.vetoed(other, GATED)
        new, changed = rt.rescore([_row(other)], GATED)
        assert changed == [] and new[0]["named"] == "channel_skew"
    # a raw error within 2 standard errors passed the raw test: not vetoed (already judged on the others)
    assert not rt.vetoed(dict(worse, heldout_improvement_raw_pct=-40.0), GATED)


def test_a_let_through_candidate_tied_with_the_gated_name_goes_to_the_tie_rule():
    # effects.md order names membrane_viscoelasticity before sensor_lag when the BICs are within BIC_DECISIVE
    lag = _c("sensor_lag[p_air_mmHg]", 80.0, -20.0, 5.0, -40.0, False, aliases=["membrane_viscoelasticity"])
    visco = _c("membrane_viscoelasticity", 79.0, 3.0, 2.0, -41.0, True, aliases=["sensor_lag[p_air_mmHg]"])
    row = bench_row("sensor_lag", 6701, "membrane_viscoelasticity", ranking=[lag, visco])
    new, changed = rt.rescore([row], GATED)
    assert changed == [] and new[0] is row


def test_the_committed_samples_re_scored_change_only_rows_a_vetoed_candidate_now_names():
    res = rt.report()
    from verify.benchmarks.chamber_replicate import SAMPLE_LOGS
    from verify.benchmarks.diagnose_chamber import read_log

    rows = {(r["effect"], r["seed"]): r for p in SAMPLE_LOGS.values() for r in read_log(p)}
    assert res["pooled"]["of"] == sum(r["effect"] != "none" for r in rows.values())
    assert res["pooled"]["as_logged"] == sum(r["correct"] for r in rows.values() if r["effect"] != "none")
    gained = sum(c["right"] for c in res["changed"])
    lost = sum(rows[(c["effect"], c["seed"])]["correct"] for c in res["changed"])
    assert res["pooled"]["without_raw_test"] == res["pooled"]["as_logged"] + gained - lost
    for c in res["changed"]:
        logged = rows[(c["effect"], c["seed"])]
        # the new first name is a family the raw test alone had stopped on that row
        assert any(rt.vetoed(x, res["gated_threshold_pct"]) and x["key"].split("[")[0] == c["now"]
                   for x in logged["ranking"])
    # with the condition kept (no candidate within 0 standard errors is worse), nothing changes
    assert rt.rescore(list(rows.values()), res["gated_threshold_pct"], max_z=0.0)[1] == []
    assert res["null_records"] == 46


@pytest.mark.parametrize("bad", ["-1", "nan"])
def test_a_negative_or_nan_max_z_is_refused(bad, capsys):
    assert rt.main(["--max-z", bad]) == 2
    assert "--max-z must be 0 or more" in capsys.readouterr().err
