"""The CLI front end: discovery, errors, exit codes."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import pytest

from ref.atomic import write_json, atomic_path
from ref.errors import KitError
from verify.cli import build_parser


def _leaf_parsers(parser, prefix=""):
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield prefix.strip(), parser
        return
    for action in subs:
        for name, child in action.choices.items():
            yield from _leaf_parsers(child, f"{prefix} {name}")


def test_every_command_registers_a_handler():
    parser = build_parser()
    leaves = dict(_leaf_parsers(parser))
    assert {"report", "bench", "golden verify"} <= set(leaves)
    for name, p in leaves.items():
        assert callable(p.get_default("func")), f"'compliance {name}' has no handler"


def test_kit_error_names_file_field_value():
    e = KitError("must be positive", file="x.json", field="slope", value=-1)
    assert "x.json" in str(e) and "'slope'" in str(e) and "-1" in str(e)


def test_unknown_command_exits_nonzero():
    proc = subprocess.run([sys.executable, "-m", "verify.cli", "no-such-command"], capture_output=True, text=True)
    assert proc.returncode != 0
    assert "invalid choice" in proc.stderr


def test_atomic_write_keeps_old_file_on_failure(tmp_path):
    target = tmp_path / "out.json"
    write_json(target, {"a": 1})
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert json.loads(target.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_atomic_json_refuses_nan(tmp_path):
    with pytest.raises(ValueError):
        write_json(tmp_path / "n.json", {"x": float("nan")})
    assert not (tmp_path / "n.json").exists()


def test_atomic_output_gets_the_umask_mode_not_mkstemps_0600(tmp_path):
    import os

    write_json(tmp_path / "m.json", {"a": 1})
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "m.json").stat().st_mode & 0o777 == 0o666 & ~umask


def test_bench_runs_every_group_and_passes_over_the_scripts(monkeypatch):
    """`compliance bench` without --only walks all of verify/benchmarks/, where experiment scripts
    (no ``run``) sit beside the groups; each group's run is stubbed, so this is the walk, not the figures."""
    from verify import bench
    from verify.plugins import discover

    mods = discover("verify.benchmarks")
    groups = [m for m in mods if hasattr(m, "run")]
    assert groups and len(groups) < len(mods)  # both kinds are there, or the test tests nothing
    for m in groups:
        key = m.__name__.rsplit(".", 1)[-1]
        monkeypatch.setattr(m, "run", lambda quick, explicit=False, _k=key: {f"{_k}_figure": quick})
    res = bench.run_benchmarks(quick=True)
    assert {k for k in res if not k.startswith("_")} == {f"{m.__name__.rsplit('.', 1)[-1]}_figure" for m in groups}
    assert set(res["_wall_s"]) == {m.__name__.rsplit(".", 1)[-1] for m in groups}
