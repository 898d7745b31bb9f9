"""verify.benchmarks.chamber_replicate: the benchmark's design on seeds nothing else uses, resumable, scored with
its intervals; a bad log is refused and left as it was."""

from __future__ import annotations

import json

import pytest

from tests.bench_rows import answering_none
from verify.benchmarks import chamber_replicate as rep


def test_the_replicate_covers_every_family_on_seeds_no_other_run_uses():
    from verify.benchmarks.chamber_tie_rules import FRESH_SEED0, TIE_FAMILIES
    from verify.benchmarks.diagnose_chamber import benchmark_cases
    from verify.diagnose.calibrate_chamber import SEED0 as CAL_SEED0
    from verify.synth import FAMILIES

    cases = rep.replicate_cases(1, 5)
    assert sorted(e for e, _ in cases if e != "none") == sorted(FAMILIES)
    assert sum(e == "none" for e, _ in cases) == 5
    seeds = {s for _, s in cases}
    assert len(seeds) == len(cases)
    others = ({s for _, s in benchmark_cases(5, 10)}
              | set(range(CAL_SEED0, CAL_SEED0 + 100))
              | {FRESH_SEED0 + 100 * i + k for i in range(len(TIE_FAMILIES)) for k in range(10)})
    assert not seeds & others
    # the second replicate: its own seeds, apart from the first's and from every other run's
    second = {s for _, s in rep.replicate_cases(2, 5, rep.SECOND_SEED0)}
    assert len(second) == 35 and not second & (others | {s for _, s in rep.replicate_cases(2, 5)})
    assert others <= rep.seeds_in_use(rep.SECOND_SEED0) and not second & rep.seeds_in_use(rep.SECOND_SEED0)
    # the third: apart from both, from the later-step calibration's and from the two-effect benchmark's seeds
    from verify.benchmarks.chamber_pairs import PAIR_SEED0
    third = {s for _, s in rep.replicate_cases(2, 5, rep.THIRD_SEED0)}
    assert len(third) == 35 and not third & rep.seeds_in_use(rep.THIRD_SEED0)
    assert not third & (second | set(range(PAIR_SEED0, PAIR_SEED0 + 100)))
    assert third <= rep.seeds_in_use(rep.SECOND_SEED0) and third <= rep.seeds_in_use(rep.REPLICATE_SEED0)
    # the fourth to tenth: apart from every other run, and kept apart from by the others
    for origin in (rep.FOURTH_SEED0, rep.FIFTH_SEED0, rep.SIXTH_SEED0, rep.SEVENTH_SEED0, rep.EIGHTH_SEED0,
                   rep.NINTH_SEED0, rep.TENTH_SEED0):
        mine = {s for _, s in rep.replicate_cases(2, 5, origin)}
        assert len(mine) == 35 and not mine & rep.seeds_in_use(origin)
        assert not mine & set(range(PAIR_SEED0, PAIR_SEED0 + 100))
        assert mine <= rep.seeds_in_use(rep.THIRD_SEED0)


def test_an_origin_whose_seeds_another_run_uses_is_refused(tmp_path, capsys):
    """--seed0 at the benchmark's origin (100) would diagnose the benchmark's own recordings again."""
    assert rep.main([str(tmp_path / "r.jsonl"), "--seed0", "100"]) == 2
    assert "--seed0 100: seeds another run uses, first 100" in capsys.readouterr().err
    assert not (tmp_path / "r.jsonl").exists()


def test_a_run_logs_every_case_and_a_second_run_resumes_it(tmp_path, monkeypatch, capsys):
    import verify.diagnose.bench_cases as bench_cases

    out = tmp_path / "replicate.jsonl"
    ran: list = []
    monkeypatch.setattr(bench_cases, "run_cases", answering_none(ran))
    assert rep.main([str(out), "--none", "2", "--duration", "20"]) == 0
    res = json.loads(capsys.readouterr().out)
    cases = rep.replicate_cases(1, 2)
    assert ran == cases
    assert len(out.read_text().splitlines()) == len(cases)
    # the stand-in answers none: every effect case missed, every no-effect one right
    assert res["chamber_family_accuracy"] == 0.0 and res["chamber_none_accuracy"] == 1.0
    assert res["chamber_none_accuracy_ci95"][1] == 1.0 and res["chamber_family_accuracy_ci95"][0] == 0.0
    ran.clear()
    assert rep.main([str(out), "--none", "2", "--duration", "20"]) == 0
    assert ran == [] and json.loads(capsys.readouterr().out)["chamber_cases_resumed"] == len(cases)


def test_a_log_that_is_not_json_lines_is_refused_and_left_as_it_was(tmp_path, capsys):
    out = tmp_path / "replicate.jsonl"
    out.write_text("not json\n")
    assert rep.main([str(out)]) == 2
    err = capsys.readouterr().err
    assert str(out) in err and "row 1" in err
    assert out.read_text() == "not json\n"


@pytest.mark.parametrize("argv,needle", [(["--per-family", "0"], "--per-family must be at least 1, got 0"),
                                         (["--none", "-1"], "--none must be at least 0, got -1"),
                                         (["--workers", "0"], "--workers must be at least 1, got 0")])
def test_bad_counts_are_refused(tmp_path, capsys, argv, needle):
    assert rep.main([str(tmp_path / "r.jsonl"), *argv]) == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "r.jsonl").exists()
