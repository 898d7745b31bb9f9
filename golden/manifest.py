"""The golden vectors' manifest: capture (stimuli -> firmware -> vectors) and the staleness check.

``golden/vectors/manifest.json`` records, for each set, the SHA-256 of its
stimulus file, its raw tick stream, its vector file and its raw record stream;
and for the whole capture the SHA-256 of every firmware source, the generated
header and table, the compiler and the flags. ``check`` fails, naming the
file, when the firmware or a stimulus changed and the vectors did not -- by
the hashes, and by re-running every stimulus through a fresh host build and
comparing the output bytes.

Never: writes a vector that did not come from the C harness, or writes
anything in ``check``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from ref.errors import KitError

ROOT = Path(__file__).resolve().parents[1]
VECTORS_DIR = ROOT / "golden" / "vectors"
MANIFEST_NAME = "manifest.json"
FORMAT = "compliance-golden-manifest/1"
STIM_SUFFIX, VECT_SUFFIX = ".stim", ".vec"


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    return sha256_bytes(Path(path).read_bytes())


def firmware_files(root: Path = ROOT) -> dict[str, Path]:
    """Every file the vectors depend on, by repo-relative path (sources, headers, harness main)."""
    from golden.build import FIRMWARE_HEADERS, FIRMWARE_SOURCES, HARNESS_MAIN, ROOT as BROOT

    return {str(p.relative_to(BROOT)): Path(root) / p.relative_to(BROOT)
            for p in (*FIRMWARE_SOURCES, *FIRMWARE_HEADERS, HARNESS_MAIN)}


GENERATED = ("golden/firmware/include/ck_params.h", "golden/firmware/src/ck_tables.c")


@dataclass
class SetResult:
    name: str
    family: str
    ticks: int
    stimulus: Path
    vectors: Path


def _set_entry(name: str, family: str, stim_path: Path, vec_path: Path, n_ticks: int, stream: bytes,
               records: bytes) -> dict:
    return {"name": name, "family": family, "ticks": n_ticks,
            "stimulus": stim_path.name, "stimulus_sha256": sha256_file(stim_path),
            "stimulus_stream_sha256": sha256_bytes(stream),
            "vectors": vec_path.name, "vectors_sha256": sha256_file(vec_path),
            "records_sha256": sha256_bytes(records),
            "stimulus_bytes": stim_path.stat().st_size, "vectors_bytes": vec_path.stat().st_size}


def capture(vectors_dir: Path = VECTORS_DIR, sets: Iterable[str] | None = None, keep_stimuli: bool = False,
            compiler: str = "gcc", log=print) -> dict:
    """(Re)write stimuli, vectors and manifest. With ``sets``, only those are re-captured and
    the other entries of an existing manifest are kept. Every file is written atomically,
    the manifest last."""
    from golden import build, stimuli
    from golden.stimulus import read_stimulus, tick_stream_bytes, write_stimulus
    from golden.vectors import write_vectors
    from ref.atomic import atomic_dir, write_json
    import golden.header as header

    vectors_dir = Path(vectors_dir)
    if header.stale_files():
        raise KitError("generated header is stale: run python -m golden.header first",
                       file=str(header.stale_files()[0]), field="header")
    names = list(sets) if sets else list(stimuli.SETS)
    for n in names:
        if n not in stimuli.SETS:
            raise KitError(f"unknown stimulus set (known: {', '.join(stimuli.SETS)})", field="set", value=n)
    old = load_manifest(vectors_dir) if (vectors_dir / MANIFEST_NAME).exists() else None
    exe = build.build_harness(compiler)
    entries = {e["name"]: e for e in (old or {}).get("sets", [])} if sets else {}
    # Everything is built in a staging folder and moved in only when the whole capture
    # succeeded (ref.atomic.atomic_dir): a failed capture leaves the old set untouched.
    with atomic_dir(vectors_dir) as staging:
        for name in names:
            spec = stimuli.SETS[name]
            stim_path = staging / f"{name}{STIM_SUFFIX}"
            vec_path = staging / f"{name}{VECT_SUFFIX}"
            old_stim = vectors_dir / stim_path.name
            if keep_stimuli and old_stim.exists():
                stim = read_stimulus(old_stim)
                stim_path.write_bytes(old_stim.read_bytes())
            else:
                log(f"generating stimulus {name} ...")
                stim = spec.build()
                write_stimulus(stim_path, stim)
            n_ticks, records = build.run_harness_raw(stim_path, exe)
            live = stim.meta.get("in_loop_records_sha256")
            if live is not None and live != sha256_bytes(records):
                # firmware in the loop: the open-loop replay must give what the plant saw
                raise RuntimeError(f"{name}: the harness replay differs from the firmware-in-the-loop run")
            write_vectors(vec_path, n_ticks, records, {"set": name, "stimulus": stim_path.name})
            for pth in (stim_path, vec_path):
                pth.chmod(0o644)  # atomic writes create 0600 temporaries
            entries[name] = _set_entry(name, spec.family, stim_path, vec_path, n_ticks, tick_stream_bytes(stim),
                                       records)
            log(f"  {name}: {n_ticks} ticks, stimulus {stim_path.stat().st_size} B, "
                f"vectors {vec_path.stat().st_size} B")
        ordered = [entries[n] for n in stimuli.SETS if n in entries] + [e for n, e in entries.items()
                                                                        if n not in stimuli.SETS]
        man = {
            "format": FORMAT,
            "compiler": compiler,
            "compiler_version": build.compiler_version(compiler),
            "flags": build.harness_flags(False),
            "firmware_sources": {rel: sha256_file(p) for rel, p in firmware_files().items()},
            "generated": {rel: sha256_file(ROOT / rel) for rel in GENERATED},
            "generator_sha256": header.generator_hash(),
            "total_ticks": sum(e["ticks"] for e in ordered),
            "total_bytes": sum(e["stimulus_bytes"] + e["vectors_bytes"] for e in ordered),
            "sets": ordered,
        }
        write_json(staging / MANIFEST_NAME, man)
        (staging / MANIFEST_NAME).chmod(0o644)
    return man


def load_manifest(vectors_dir: Path = VECTORS_DIR) -> dict:
    path = Path(vectors_dir) / MANIFEST_NAME
    from ref.user_values import parse_json_text

    try:
        man = parse_json_text(path.read_text(encoding="utf-8"), path)
    except FileNotFoundError as exc:
        raise KitError("no manifest: run `compliance golden capture`", file=path) from exc
    except UnicodeDecodeError as exc:
        raise KitError(f"not JSON ({exc})", file=path) from exc
    except OSError as exc:
        raise KitError(f"cannot read ({exc.strerror})", file=path) from exc
    if not isinstance(man, dict) or man.get("format") != FORMAT:
        raise KitError(f"not a golden manifest (format must be {FORMAT!r})", file=path, field="format",
                       value=man.get("format") if isinstance(man, dict) else None)
    for k in ("firmware_sources", "generated", "sets"):
        if k not in man:
            raise KitError("missing key", file=path, field=k)
    _check_structure(man, path)
    return man


# Per-set keys that check, capture and `golden verify` (verify.model_check) index, and their JSON type.
SET_KEYS = {"name": str, "family": str, "stimulus": str, "vectors": str, "ticks": int, "stimulus_sha256": str,
            "vectors_sha256": str, "stimulus_stream_sha256": str, "records_sha256": str, "stimulus_bytes": int,
            "vectors_bytes": int}
# Top-level keys the report's firmware section reads, beside those load_manifest asks for first.
TOP_KEYS = {"compiler_version": str, "total_ticks": int, "total_bytes": int}


def _check_type(v, typ: type, path: Path, field: str) -> None:
    """KitError unless ``v`` is a string, or an integer count (0 or more; not a bool), as ``typ`` says."""
    from ref.user_values import short_value

    if not isinstance(v, typ) or isinstance(v, bool):
        raise KitError(f"must be {'an integer' if typ is int else 'a string'}", file=path, field=field,
                       value=short_value(v))
    if typ is int and not 0 <= v <= 2**63 - 1:  # a count of ticks or bytes
        raise KitError("must be a count (0 or more)", file=path, field=field, value=short_value(v))


def _check_structure(man: dict, path: Path) -> None:
    """KitError naming the key path and value where the manifest's shape is not FORMAT.md's, so
    that check, capture and verify can index it without a TypeError or KeyError."""
    from ref.user_values import short_value

    for key, typ in TOP_KEYS.items():
        if key not in man:
            raise KitError("missing key", file=path, field=key)
        _check_type(man[key], typ, path, key)
    for k in ("firmware_sources", "generated"):  # repo path -> SHA-256
        m = man[k]
        if not isinstance(m, dict):
            raise KitError("must be an object (repo path -> SHA-256)", file=path, field=k, value=short_value(m))
        for rel, digest in m.items():
            if not isinstance(digest, str):
                raise KitError("must be a SHA-256 string", file=path, field=f"{k}.{rel}", value=short_value(digest))
    if not isinstance(man["sets"], list):
        raise KitError("must be a list of set entries", file=path, field="sets", value=short_value(man["sets"]))
    for i, e in enumerate(man["sets"]):
        if not isinstance(e, dict):
            raise KitError("set entry must be an object", file=path, field=f"sets[{i}]", value=short_value(e))
        for key, typ in SET_KEYS.items():
            if key not in e:
                raise KitError("missing key", file=path, field=f"sets[{i}].{key}")
            _check_type(e[key], typ, path, f"sets[{i}].{key}")
        extra = sorted(set(e) - set(SET_KEYS))
        if extra:  # a misspelt key would otherwise pass unread (capture writes exactly SET_KEYS)
            raise KitError(f"unknown key (a set has {', '.join(SET_KEYS)})", file=path,
                           field=f"sets[{i}].{extra[0]}", value=short_value(e[extra[0]]))
        first = next(j for j, other in enumerate(man["sets"]) if other.get("name") == e["name"])
        if first != i:  # check and verify would run the set twice, capture write it twice
            raise KitError(f"set named twice (also sets[{first}])", file=path, field=f"sets[{i}].name",
                           value=e["name"])
        for key in ("stimulus", "vectors"):
            # a file name beside the manifest: a path could point outside the vector folder
            if e[key] in ("", ".", "..") or Path(e[key]).name != e[key]:
                raise KitError("must be a file name in the vector folder", file=path, field=f"sets[{i}].{key}",
                               value=e[key])


def check(vectors_dir: Path = VECTORS_DIR, root: Path = ROOT, compiler: str = "gcc", rerun: bool = True,
          log=print) -> list[str]:
    """Problems found (empty list: vectors current). Each names the file at fault."""
    from golden import build
    from golden.vectors import read_raw_records
    import golden.header as header

    from golden.stimuli import SETS

    vectors_dir, root = Path(vectors_dir), Path(root)
    man = load_manifest(vectors_dir)
    problems: list[str] = []
    if Path(root) == ROOT:
        for p in header.stale_files():
            problems.append(f"{p.relative_to(ROOT)}: generated file is stale (python -m golden.header)")
    if vectors_dir.resolve() == VECTORS_DIR.resolve():
        have = {e["name"] for e in man["sets"]}
        for name in SETS:
            if name not in have:
                problems.append(f"{vectors_dir / (name + VECT_SUFFIX)}: set {name} has no captured vectors "
                                f"(compliance golden capture --set {name})")
    if man.get("flags") != build.harness_flags(False):
        problems.append(f"{vectors_dir / MANIFEST_NAME}: captured with flags {man.get('flags')}, "
                        f"the harness now builds with {build.harness_flags(False)}")
    for rel, p in firmware_files(root).items():
        want = man["firmware_sources"].get(rel)
        if want is None:
            problems.append(f"{rel}: firmware file not in the manifest (recapture: compliance golden capture)")
        elif not p.exists():
            problems.append(f"{rel}: firmware file missing")
        elif sha256_file(p) != want:
            problems.append(f"{rel}: firmware source changed since the vectors were captured "
                            f"(recapture: compliance golden capture)")
    for rel in GENERATED:
        p = root / rel
        if p.exists() and sha256_file(p) != man["generated"].get(rel):
            problems.append(f"{rel}: generated file changed since the vectors were captured")
    exe = build.build_harness(compiler, root=root) if rerun else None
    for e in man["sets"]:
        stim_path, vec_path = vectors_dir / e["stimulus"], vectors_dir / e["vectors"]
        if not stim_path.exists():
            problems.append(f"{stim_path}: stimulus missing")
            continue
        if sha256_file(stim_path) != e["stimulus_sha256"]:
            problems.append(f"{stim_path}: stimulus changed since its vectors were captured "
                            f"(vectors {vec_path.name} not recaptured)")
        if not vec_path.exists():
            problems.append(f"{vec_path}: vector file missing")
            continue
        if sha256_file(vec_path) != e["vectors_sha256"]:
            problems.append(f"{vec_path}: vector file differs from the manifest")
        if rerun:
            n_ticks, records = build.run_harness_raw(stim_path, exe)
            _, committed = read_raw_records(vec_path)
            if records != committed:
                problems.append(f"{vec_path}: the firmware built now produces different vectors "
                                f"from {stim_path.name} (first difference at byte "
                                f"{_first_diff(records, committed)}; recapture)")
            elif sha256_bytes(records) != e["records_sha256"]:
                problems.append(f"{vec_path}: record hash differs from the manifest")
            log(f"  {e['name']}: {n_ticks} ticks {'OK' if records == committed else 'DIFFERENT'}")
    return problems


def _first_diff(a: bytes, b: bytes) -> int:
    n = min(len(a), len(b))
    for i in range(n):
        if a[i] != b[i]:
            return i
    return n
