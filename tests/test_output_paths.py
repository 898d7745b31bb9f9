"""Output paths the system refuses: each is a clear error naming the path, exit 2, before the work, and an
existing result is the old set or the new one (ref.atomic; docs/bad_input.md, "Output paths")."""

from __future__ import annotations

import json
import hashlib
import os
from pathlib import Path

import pytest

from ref.atomic import atomic_dir, atomic_path, check_out_dir, check_out_file
from ref.errors import KitError
from verify.cli import main


def _digest(d: Path) -> dict[str, str]:
    """Every file under ``d`` (hidden ones too) and its content hash."""
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


def _old_set(d: Path) -> dict[str, str]:
    d.mkdir()
    (d / "a.txt").write_text("old a\n")
    (d / "b.txt").write_text("old b\n")
    return _digest(d)


def test_check_out_dir_and_file_refuse_what_cannot_become_the_output(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    with pytest.raises(KitError, match="exists and is not a folder") as e:
        check_out_dir(f)
    assert str(f) in str(e.value) and "--out" in str(e.value)
    with pytest.raises(KitError, match="a file is in the way") as e:
        check_out_dir(f / "sub" / "deeper")
    assert str(f) in str(e.value)
    with pytest.raises(KitError, match="is a folder, not a file"):
        check_out_file(tmp_path)
    with pytest.raises(KitError, match="a file is in the way"):
        check_out_file(f / "x.txt")
    assert check_out_dir(tmp_path / "new" / "dir") == tmp_path / "new" / "dir"  # can be made: fine
    assert not (tmp_path / "new").exists()  # a check makes nothing


def test_atomic_dir_refuses_a_file_target_before_its_body_runs(tmp_path):
    f = tmp_path / "afile"
    f.write_text("keep\n")
    ran = []
    with pytest.raises(KitError, match="exists and is not a folder"):
        with atomic_dir(f):
            ran.append(1)
    assert not ran and f.read_text() == "keep\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # no staging left


def test_a_folder_in_the_way_of_one_output_file_changes_nothing(tmp_path):
    out = tmp_path / "res"
    before = _old_set(out)
    (out / "c.txt").mkdir()  # a folder where the new set puts a file
    (out / "c.txt" / "inside").write_text("mine\n")
    before = _digest(out)
    with pytest.raises(KitError, match="a folder is in the way of an output file") as e:
        with atomic_dir(out) as stage:
            for name in ("a.txt", "b.txt", "c.txt"):
                (stage / name).write_text(f"new {name}\n")
    assert str(out / "c.txt") in str(e.value)
    assert _digest(out) == before  # a.txt and b.txt are the old ones
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_a_move_that_fails_midway_puts_the_old_files_back(tmp_path, monkeypatch):
    import ref.atomic as A

    out = tmp_path / "res"
    before = _old_set(out)
    real = os.replace
    calls = []

    def flaky(src, dst):
        calls.append(Path(dst).name)
        staged = Path(src).parent.name.startswith(".res.") and ".old." not in Path(src).parent.name
        if Path(src).name == "b.txt" and staged:
            raise OSError(28, "No space left on device", str(dst))
        return real(src, dst)

    monkeypatch.setattr(A.os, "replace", flaky)
    with pytest.raises(KitError, match="No space left on device; the folder is as it was"):
        with atomic_dir(out) as stage:
            for name in ("a.txt", "a/deeper/x.txt", "b.txt", "new.txt"):
                (stage / name).parent.mkdir(parents=True, exist_ok=True)
                (stage / name).write_text(f"new {name}\n")
    assert "a.txt" in calls and "x.txt" in calls  # both had been swapped in before b.txt failed
    assert _digest(out) == before and not (out / "a").exists()  # the new subfolders went with them
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]
    # a target the failed run had to make is not left behind either, nor the parent made for it
    with pytest.raises(KitError, match="the folder is as it was"):
        with atomic_dir(tmp_path / "fresh" / "res") as stage:
            (stage / "b.txt").write_text("new b\n")
    monkeypatch.setattr(A.os, "replace", real)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


@pytest.mark.parametrize("kind", ["dir", "file"])
def test_a_run_that_fails_leaves_no_folder_it_made_and_one_that_succeeds_keeps_them(tmp_path, kind):
    """--out a/b/res where a does not exist: a run that raises takes a and a/b away again; a folder that was
    there before, or that something else filled meanwhile, stays."""
    (tmp_path / "kept").mkdir()
    target = tmp_path / "kept" / "a" / "b" / ("res" if kind == "dir" else "res.json")
    opener = atomic_dir if kind == "dir" else atomic_path
    with pytest.raises(RuntimeError, match="the run failed"):
        with opener(target) as stage:
            if kind == "dir":
                (stage / "x.txt").write_text("half\n")
            raise RuntimeError("the run failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept"] and not any((tmp_path / "kept").iterdir())
    # a folder another writer filled meanwhile is not removed
    with pytest.raises(RuntimeError):
        with opener(target):
            (tmp_path / "kept" / "a" / "theirs.txt").write_text("theirs\n")
            raise RuntimeError("the run failed")
    assert (tmp_path / "kept" / "a" / "theirs.txt").read_text() == "theirs\n"
    assert not (tmp_path / "kept" / "a" / "b").exists()
    with opener(target) as stage:
        if kind == "dir":
            (stage / "x.txt").write_text("whole\n")
        else:
            stage.write_text("whole\n")
    assert (target / "x.txt" if kind == "dir" else target).read_text() == "whole\n"


def test_atomic_path_names_the_output_not_its_temporary_file(tmp_path):
    d = tmp_path / "isdir.parquet"
    d.mkdir()
    with pytest.raises(KitError) as e:
        with atomic_path(d):
            pass
    assert str(d) in str(e.value) and ".tmp" not in str(e.value)


def test_a_csv_pair_whose_sidecar_place_is_a_folder_leaves_the_old_csv(tmp_path):
    from ref.recording import FORMAT_ID, write_recording
    from tests.test_bad_input_catalogue import _frame

    csv = tmp_path / "pair.csv"
    csv.write_text("old\n")
    (tmp_path / "pair.json").mkdir()
    (tmp_path / "pair.json" / "x").write_text("x")
    with pytest.raises(KitError) as e:
        write_recording(_frame(), {"format": FORMAT_ID, "sample_rate_hz": 512}, csv)
    assert str(tmp_path / "pair.json") in str(e.value)
    assert csv.read_text() == "old\n"


def test_write_synth_replaces_the_whole_set_or_nothing(tmp_path):
    from types import SimpleNamespace

    from ref.recording import FORMAT_ID
    from tests.test_bad_input_catalogue import _frame
    from verify.synth import write_synth

    def synth(seed: int) -> SimpleNamespace:  # what write_synth reads of a Synth, without its minute of runs
        return SimpleNamespace(recording=_frame(), sidecar={"format": FORMAT_ID, "sample_rate_hz": 512, "seed": seed},
                               truth={"effect": "none", "seed": seed})

    out = tmp_path / "res"
    assert write_synth(synth(1), out) == out / "recording.csv"
    assert sorted(p.name for p in out.iterdir()) == ["recording.csv", "recording.json", "truth.json"]
    (out / "truth.json").unlink()
    (out / "truth.json").mkdir()
    before = _digest(out)
    with pytest.raises(KitError, match="a folder is in the way"):
        write_synth(synth(2), out)
    assert _digest(out) == before  # recording.csv and .json are still seed 1's


@pytest.mark.parametrize("argv", [
    ["synth", "--effect", "none", "--seed", "1", "--duration", "5", "--out", "{f}"],
    ["simulate", "--experiment", "staircase", "--out", "{f}"],
    ["simulate", "--experiment", "nonlinear", "--out", "{f}/sub"],
    ["tune", "--quick", "--no-rate", "--out", "{f}"],
    ["budget", "--quick", "--out", "{f}"],
    ["report", "--quick", "--out", "{f}/sub"],
    ["curve", "frames", "ref/data/curves/arctan_aorta.json", "--out", "{f}/x.txt"],
    ["golden", "run", "--engine", "model", "--stimulus", "golden/vectors/edge_protocol.stim", "--out", "{f}/m.vec"],
])
def test_a_bad_out_path_fails_at_once_naming_it(argv, tmp_path, capsys, monkeypatch):
    """Each command checks --out before its work: these would take minutes if they got that far (a stub that
    fails the test stands in for the work where the command has one entry point to it)."""
    import time

    import verify.tuning
    import ref.experiments

    def work(*_a, **_k):
        raise AssertionError("the work started before --out was checked")

    monkeypatch.setattr(ref.experiments, "run_schedule", work)
    monkeypatch.setattr(verify.tuning, "tune", work)
    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    f = tmp_path / "afile"
    f.write_text("keep\n")
    t0 = time.perf_counter()
    assert main([a.replace("{f}", str(f)) for a in argv]) == 2
    err = capsys.readouterr().err
    assert str(f) in err and "--out" in err and "Traceback" not in err
    assert time.perf_counter() - t0 < 5.0 and f.read_text() == "keep\n"


@pytest.mark.parametrize("command", [["synth", "--effect", "none", "--out", "{d}"],
                                     ["tune", "--quick", "--out", "{d}"],
                                     ["panel", "--no-browser", "--port", "0"]])
def test_a_negative_seed_is_refused(command, tmp_path, capsys):
    argv = [a.replace("{d}", str(tmp_path / "o")) for a in command] + ["--seed", "-1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "field '--seed'" in err and "value -1" in err and "seed must lie in 0..4294967295" in err
    assert not (tmp_path / "o").exists()


def test_an_os_error_on_a_path_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    """The CLI's backstop: a path the system refuses where no check foresaw it."""
    import verify.commands.report as R

    def refused(_args):
        raise PermissionError(13, "Permission denied", str(tmp_path / "locked"))

    monkeypatch.setattr(R, "_run", refused)  # register() binds it when main builds the parser
    assert main(["report"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"compliance report: error: {tmp_path / 'locked'}: Permission denied"]


def test_a_folder_the_system_refuses_is_found_by_trying_not_by_permission_bits(tmp_path):
    """/proc takes no new entry even for root, whom permission bits do not bind."""
    with pytest.raises(KitError, match="cannot write in this folder") as e:
        check_out_dir("/proc/compliance-out")
    assert str(e.value).startswith("/proc, field '--out'")
    with pytest.raises(KitError, match="cannot write in this folder"):
        check_out_file("/proc/compliance-frames.txt")
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    check_out_dir(tmp_path / "fine")
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # the probe leaves nothing


def test_a_linked_out_folder_is_written_through_the_link_and_a_broken_link_is_refused(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (real / "a.txt").write_text("old a\n")
    link = tmp_path / "link"
    link.symlink_to(real)
    with atomic_dir(link) as stage:
        (stage / "a.txt").write_text("new a\n")
    assert link.is_symlink() and (real / "a.txt").read_text() == "new a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]
    broken = tmp_path / "broken"
    broken.symlink_to(tmp_path / "nowhere")
    with pytest.raises(KitError, match="is a broken symbolic link") as e:
        check_out_dir(broken)
    assert str(broken) in str(e.value) and "nowhere" in str(e.value)


def test_a_seed_beyond_a_schedule_seed_is_refused_before_the_run(tmp_path, capsys, monkeypatch):
    import ref.experiments

    def work(*_a, **_k):
        raise AssertionError("the run started before --seed was checked")

    monkeypatch.setattr(ref.experiments, "run_schedule", work)
    big = str(2**70)
    assert main(["simulate", "--experiment", "staircase", "--seed", big, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "field '--seed'" in err and big in err and "0..4294967295" in err
    assert main(["simulate", "--experiment", "nonlinear", "--seed", big, "--out", str(tmp_path / "o")]) == 2
    assert "field '--seed'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_short_value_keeps_a_message_readable():
    from ref.user_values import short_value

    assert short_value(12) == 12 and short_value("abc") == "abc" and short_value(1.5) == 1.5
    assert short_value(10**400) == "1" + "0" * 19 + "..."
    assert short_value("x" * 50) == "x" * 20 + "..."
    assert short_value({"a": 10**400}) == "{'a': 10000000000000..."
    assert short_value({"a": 10**5000}) == "<dict too large to show>"


def test_the_benchmark_clis_refuse_a_case_log_they_cannot_write_before_the_first_case(tmp_path, monkeypatch, capsys):
    """A case log under a file (or /proc) was found only when the first case, minutes in, tried to append to it:
    the replicate, tie-rule and pair CLIs now stop at once, exit 2, naming the log."""
    import verify.diagnose.bench_cases as bench_cases
    from verify.benchmarks import chamber_pairs, chamber_replicate, chamber_tie_rules

    def must_not_run(*a, **k):
        raise AssertionError("diagnosed a case before checking the log")

    monkeypatch.setattr(bench_cases, "run_cases", must_not_run)
    monkeypatch.setattr(chamber_pairs, "diagnose_pair", must_not_run)
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    bad = str(blocker / "log.jsonl")
    for run in (lambda: chamber_replicate.main([bad, "--seed0", str(chamber_replicate.NINTH_SEED0)]),
                lambda: chamber_tie_rules.main(["--w-gain", bad]),
                lambda: chamber_pairs.main([bad, "--n", "1"])):
        assert run() == 2
        err = capsys.readouterr().err
        assert str(blocker) in err and "case log" in err, err
    assert blocker.read_text() == "x"


def test_map_committed_refuses_a_case_log_it_cannot_write_before_the_first_case(tmp_path):
    """The synth experiments (chamber_synth_experiment, chamber_limits, chamber_pump_input, chamber_visible) run
    their cases through ``map_committed``: a log it cannot write stops it before any case, naming the log."""
    from ref.errors import KitError
    from verify.benchmarks.chamber_synth_experiment import map_committed

    ran = []
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    with pytest.raises(KitError) as exc:
        map_committed(lambda r: ran.append(r) or r, [{"effect": "none", "seed": 1}], log=blocker / "log.jsonl",
                      workers=1)
    assert "case log" in str(exc.value) and str(blocker) in str(exc.value)
    assert ran == [] and blocker.read_text() == "x"


def test_a_case_log_resumes_whole_rows_and_appends_new_ones(tmp_path):
    """``map_committed`` takes the rows a log holds and runs only the others, appending each as one line."""
    from verify.benchmarks.chamber_synth_experiment import map_committed
    from verify.benchmarks.diagnose_chamber import read_log

    log = tmp_path / "log.jsonl"
    row = {"effect": "none", "seed": 1, "named": "none", "correct": True, "size_rel_noise": 0.0, "param_ok": None}
    log.write_text(json.dumps(dict(row, named="kept")) + "\n")
    ran = []
    got = map_committed(lambda r: ran.append(r["seed"]) or dict(r, named="ran"),
                        [row, dict(row, seed=2)], log=log, workers=1)
    assert ran == [2]
    assert [r["named"] for r in got] == ["kept", "ran"]
    assert [r["seed"] for r in read_log(log)] == [1, 2]
