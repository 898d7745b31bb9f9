"""verify.precompile: its tasks reach the kernels they are there for and leave them in numba's cache;
a bad --jobs is refused."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import require_tool
from verify import precompile

ROOT = Path(__file__).resolve().parents[1]


def test_a_task_leaves_its_kernels_in_the_cache(tmp_path):
    # a fresh cache directory: the lumped task is the one cheap enough to compile from nothing in a test
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), PYTHONPATH=str(ROOT))
    code = "from verify.precompile import _lumped_diagnosis; _lumped_diagnosis()"
    subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, check=True, timeout=300)
    indexed = {p.name.split(".")[1].split("-")[0] for p in tmp_path.rglob("*.nbi")}
    # the Windkessel nominal's integrator and the lumped synth's RK4 (verify/diagnose/...)
    assert {"_integrate", "_rk4"} <= indexed, sorted(indexed)


def test_every_task_is_in_exactly_one_lane():
    tasks = [t for lane in precompile.LANES for t in lane]
    assert len(tasks) == len(set(tasks))
    assert {t.__name__ for t in tasks} == {n for n in dir(precompile)
                                          if n.startswith("_") and not n.startswith("__")
                                          and callable(getattr(precompile, n)) and n != "_run_lane"}


@pytest.mark.parametrize("jobs", ["0", "3"])
def test_a_bad_job_count_is_refused(jobs, capsys):
    assert precompile.main(["--jobs", jobs]) == 2
    assert f"--jobs must be 1-{len(precompile.LANES)}, got {jobs}" in capsys.readouterr().err


def test_every_lane_runs_without_a_failure():
    # after `make test`'s own precompile the cache is warm, so this is seconds: it catches a task whose entry
    # point has moved, which would otherwise only show as a slower fresh clone
    require_tool("gcc")  # the nonlinear experiment's task builds the C firmware
    for lane in range(len(precompile.LANES)):
        for name, _, err in precompile._run_lane(lane):
            assert err == "", (name, err)


def test_a_failing_task_is_named_and_the_others_still_run(monkeypatch, capsys):
    ran = []

    def boom() -> None:
        raise RuntimeError("no such entry point")

    def fine() -> None:
        ran.append("fine")

    monkeypatch.setattr(precompile, "LANES", ((boom, fine),))
    assert precompile._run_lane(0) == [("boom", pytest.approx(0.0, abs=1.0), "RuntimeError: no such entry point"),
                                       ("fine", pytest.approx(0.0, abs=1.0), "")]
    assert ran == ["fine"]
