"""Malformed golden files through the real CLI (`verify.cli.main`): a vector file's header meta, a float
result (.npz) and a manifest of the wrong shape must give exit 2 and one error line naming the file, the
field and the value (docs/bad_input.md), never a traceback.

The bad files are built in tmp_path from the committed vectors and from a float result written here
with ``verify.engines.write_float_result`` (no engine is run).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from golden.manifest import MANIFEST_NAME, VECTORS_DIR
from golden.stimulus import CODEC_LZMA, pack_file
from golden.vectors import MAGIC, read_raw_records, read_vectors
from verify.cli import main

VEC = VECTORS_DIR / "edge_protocol.vec"


def _run(argv: list[str], capsys) -> tuple[int, str]:
    rc = main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


def _assert_kit_error(argv: list[str], capsys, *names: str) -> None:
    rc, err = _run(argv, capsys)
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1, err
    for n in names:
        assert n in err, f"{n!r} not in: {err}"


def _vec_with_meta(path: Path, meta: object) -> Path:
    n, raw = read_raw_records(VEC)
    path.write_bytes(pack_file(MAGIC, n, raw, meta, CODEC_LZMA))  # type: ignore[arg-type]
    return path


# ---- 1. vector file header meta -------------------------------------------------------------------
@pytest.mark.parametrize("meta,field,value", [
    ([1, 2], "'meta'", "[1, 2]"),
    ("abc", "'meta'", "'abc'"),
    ({"stimulus_sha256": 5}, "'meta.stimulus_sha256'", "5"),
    ({"stimulus": 5}, "'meta.stimulus'", "5"),
])
def test_vector_meta_of_the_wrong_type(tmp_path, capsys, meta, field, value):
    # a good side with a stimulus_sha256, so that the hashes are compared
    good = _vec_with_meta(tmp_path / "good.vec", {"stimulus": str(VEC.with_suffix(".stim")), "stimulus_sha256": "ab"})
    bad = _vec_with_meta(tmp_path / "bad.vec", meta)
    _assert_kit_error(["golden", "diff", str(good), str(bad)], capsys, "bad.vec", field, f"value {value}")
    _assert_kit_error(["golden", "diff", str(bad), str(VEC)], capsys, "bad.vec", field)


def test_vector_meta_object_still_diffs(tmp_path, capsys):
    good = _vec_with_meta(tmp_path / "good.vec", {"stimulus_sha256": "ab", "set": "x"})
    rc, err = _run(["golden", "diff", str(VEC), str(good)], capsys)
    assert rc == 0 and err == ""


# ---- 2. float results (.npz) ------------------------------------------------------------------------
def _float_cols() -> dict[str, np.ndarray]:
    """A well-formed float result from the committed vectors' values (good enough for the reader)."""
    v = read_vectors(VEC)
    lsb = 1 / 64
    return {"dac": v["dac"].astype(float), "integ": v["integ_q12_19"] / 2**19, "v_mL": v["v_q9_6"] * lsb,
            "v_set_mL": v["v_set_q9_6"] * lsb, "e_mL": v["e_q9_6"] * lsb, "p_fluid_mmHg": v["p_fluid_q9_6"] * lsb,
            "p_air_mmHg": v["p_air_q9_6"] * lsb, "u_mV": v["dac"] * 5000 / 4096, "mode": np.ones(v.n_ticks),
            "slope_q4_12": np.full(v.n_ticks, 4096, dtype=np.int64), "curve_kind": np.zeros(v.n_ticks, np.int64)}


@pytest.fixture()
def good_npz(tmp_path) -> Path:
    from verify.engines import write_float_result

    return write_float_result(tmp_path / "good.npz", _float_cols(), {"engine": "float", "stimulus_sha256": "ab"})


def _npz(path: Path, good: Path, **change) -> Path:
    with np.load(good) as z:
        d = {k: z[k] for k in z.files}
    d.update(change)
    np.savez_compressed(path, **{k: v for k, v in d.items() if v is not None})
    return path


def _bad_npz(kind: str, tmp_path: Path, good: Path) -> tuple[Path, str]:
    """(bad file, the text its error must contain besides the file name)."""
    p = tmp_path / "bad.npz"
    if kind == "junk":
        p.write_bytes(b"PK\x03\x04" + b"junk" * 40)
        return p, "not a float result"
    if kind == "truncated":
        p.write_bytes(good.read_bytes()[:5000])
        return p, "not a float result"
    if kind == "meta_list":
        return _npz(p, good, meta=np.array("[1, 2]")), "'meta', value [1, 2]"
    if kind == "meta_sha":
        meta = {"format": "compliance-float-result/1", "stimulus_sha256": 5}
        return _npz(p, good, meta=np.array(json.dumps(meta))), "'meta.stimulus_sha256', value 5"
    if kind == "no_curve_kind":
        return _npz(p, good, curve_kind=None), "'curve_kind'"
    if kind == "text_dac":
        return _npz(p, good, dac=np.array(["x"] * len(_float_cols()["dac"]))), "'dac'"
    if kind == "nan_dac":
        dac = _float_cols()["dac"]
        dac[3] = np.nan
        return _npz(p, good, dac=dac), "'dac', value nan"
    if kind == "short_integ":
        return _npz(p, good, integ=np.zeros(3)), "'integ', value 3"
    if kind == "short_dac":  # the first column short: it is named, not the next one
        return _npz(p, good, dac=np.zeros(3)), "'dac', value 3"
    raise AssertionError(kind)


NPZ_KINDS = ["junk", "truncated", "meta_list", "meta_sha", "no_curve_kind", "text_dac", "nan_dac", "short_integ", "short_dac"]


@pytest.mark.parametrize("kind", NPZ_KINDS)
@pytest.mark.parametrize("side", ["float_a", "float_b", "int_a", "int_b"])
def test_bad_float_result(tmp_path, capsys, good_npz, kind, side):
    bad, names = _bad_npz(kind, tmp_path, good_npz)
    other = {"float_a": (bad, good_npz), "float_b": (good_npz, bad), "int_a": (bad, VEC), "int_b": (VEC, bad)}[side]
    _assert_kit_error(["golden", "diff", *map(str, other)], capsys, "bad.npz", names)


def test_good_float_result_still_diffs(tmp_path, capsys, good_npz):
    rc, err = _run(["golden", "diff", str(good_npz), str(good_npz)], capsys)
    assert rc == 0 and err == ""
    rc, err = _run(["golden", "diff", str(good_npz), str(VEC)], capsys)
    assert rc in (0, 1) and err == ""  # compared against the bounds: within or outside, not a reader error


# ---- 3. manifests -------------------------------------------------------------------------------------
def _manifest_dir(tmp_path: Path, edit) -> Path:
    d = tmp_path / "vectors"
    d.mkdir()
    man = json.loads((VECTORS_DIR / MANIFEST_NAME).read_text())
    edit(man)
    (d / MANIFEST_NAME).write_text(json.dumps(man, indent=2))
    return d


def _drop_stimulus(man: dict) -> None:
    del man["sets"][1]["stimulus"]


MANIFEST_CASES = {
    "firmware_sources_list": (lambda m: m.update(firmware_sources=sorted(m["firmware_sources"])),
                              ("'firmware_sources'", "value \"['golden/firmware/")),
    "sets_string": (lambda m: m.update(sets="all"), ("'sets'", "value 'all'")),
    "set_without_stimulus": (_drop_stimulus, ("'sets[1].stimulus'", "missing")),
    "set_not_object": (lambda m: m["sets"].__setitem__(0, "edge_adc"), ("'sets[0]'", "'edge_adc'")),
    "ticks_text": (lambda m: m["sets"][0].update(ticks="many"), ("'sets[0].ticks'", "'many'")),
    "vectors_path": (lambda m: m["sets"][0].update(vectors="../x.vec"), ("'sets[0].vectors'", "'../x.vec'")),
    "generated_hash_int": (lambda m: m["generated"].update({"golden/firmware/src/ck_tables.c": 7}),
                           ("'generated.golden/firmware/src/ck_tables.c'", "value 7")),
    "ticks_negative": (lambda m: m["sets"][0].update(ticks=-5), ("'sets[0].ticks'", "value -5")),
    "set_twice": (lambda m: m["sets"].append(dict(m["sets"][0])), ("'sets[", "twice")),
    # a misspelt key would pass unread; the report reads family, total_ticks and compiler_version
    "set_unknown_key": (lambda m: m["sets"][2].update(tick=5), ("'sets[2].tick'", "unknown key")),
    "set_without_family": (lambda m: m["sets"][0].pop("family"), ("'sets[0].family'", "missing")),
    "total_ticks_text": (lambda m: m.update(total_ticks="lots"), ("'total_ticks'", "'lots'")),
    "no_compiler_version": (lambda m: m.pop("compiler_version"), ("'compiler_version'", "missing")),
}


@pytest.mark.parametrize("case", list(MANIFEST_CASES))
@pytest.mark.parametrize("action", [["check", "--no-rerun"], ["verify"]])
def test_bad_manifest_structure(tmp_path, capsys, case, action):
    edit, names = MANIFEST_CASES[case]
    d = _manifest_dir(tmp_path, edit)
    _assert_kit_error(["golden", action[0], "--vectors", str(d), *action[1:]], capsys, MANIFEST_NAME, *names)


def test_committed_manifest_still_loads(tmp_path):
    from golden.manifest import load_manifest

    d = tmp_path / "vectors"
    shutil.copytree(VECTORS_DIR, d)
    assert len(load_manifest(d)["sets"]) >= 1


# ---- 4. JSON a parser refuses inside a header, a result or a manifest ------------------------------------
HUGE_INT = "1" + "0" * 5000  # beyond Python's 4300-digit int-conversion limit
DEEP = "[" * 100_000 + "]" * 100_000  # beyond the recursion limit


@pytest.mark.parametrize("meta_text,why", [('{"x": ' + HUGE_INT + "}", "number out of range"),
                                           (DEEP, "nested too deeply")])
def test_meta_json_beyond_the_parser_is_a_kit_error(tmp_path, capsys, good_npz, meta_text, why):
    from golden.stimulus import HEADER, VERSION, _compress

    n, raw = read_raw_records(VEC)
    meta_b = meta_text.encode()
    vec = tmp_path / "bad.vec"
    vec.write_bytes(HEADER.pack(MAGIC, VERSION, CODEC_LZMA, 0, 0, n, len(raw), len(meta_b)) + meta_b
                    + _compress(raw, CODEC_LZMA))
    _assert_kit_error(["golden", "diff", str(VEC), str(vec)], capsys, "bad.vec", "'meta'", why)
    npz = _npz(tmp_path / "bad.npz", good_npz, meta=np.array(meta_text))
    _assert_kit_error(["golden", "diff", str(npz), str(VEC)], capsys, "bad.npz", "'meta'", why)
    d = tmp_path / "vectors"
    d.mkdir()
    (d / MANIFEST_NAME).write_text(meta_text)
    _assert_kit_error(["golden", "check", "--vectors", str(d), "--no-rerun"], capsys, MANIFEST_NAME, why)
