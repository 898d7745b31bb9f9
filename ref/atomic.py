"""Atomic output: write beside the target, fsync, rename into place.

An existing result is never half-overwritten: readers see the old file or the
new one. Never: write an output path directly.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

from ref.errors import KitError

_UMASK = os.umask(0)
os.umask(_UMASK)


def _check_parents(target: Path, field: str, probe: bool = True) -> None:
    """The folders above ``target`` exist or can be made: the nearest existing one is a folder (with ``probe``,
    one a file can be made in: tried, not asked, since permission bits do not bind root, and /proc or a
    read-only mount refuse anyway)."""
    for parent in target.parents:
        if parent.exists():
            if not parent.is_dir():
                raise KitError("cannot write: a file is in the way of the output's folder", file=parent, field=field)
            if not probe:
                return
            try:
                os.rmdir(tempfile.mkdtemp(prefix=".probe.", dir=parent))
            except OSError as exc:
                raise KitError(f"cannot write in this folder: {exc.strerror}", file=parent, field=field) from None
            return


def _resolved(target: Path, field: str) -> Path:
    """``target`` with a symbolic link followed, so a result goes where the link points and its staging folder
    sits on the same file system; a broken link is refused."""
    if target.is_symlink():
        if not target.exists():
            raise KitError("is a broken symbolic link", file=target, field=field, value=os.readlink(target))
        return Path(os.path.realpath(target))
    return target


def check_out_dir(target: str | Path, field: str = "--out") -> Path:
    """``target`` can become an output folder: it is one, or it can be made. Called before the work, so bad
    output paths fail in a second, not after a simulation."""
    target = _resolved(Path(target), field)
    if target.exists() and not target.is_dir():
        raise KitError("exists and is not a folder", file=target, field=field)
    # the result lands in target, its staging folder beside it: both places must take a new entry
    _check_parents(target / "probe", field)
    if target.exists():
        _check_parents(target, field)
    return target


def check_out_file(target: str | Path, field: str = "--out", probe: bool = True) -> Path:
    """``target`` can become an output file: it is not a folder, and its folder exists or can be made (with
    ``probe``, tried: ``_check_parents``)."""
    target = Path(target)
    if target.is_dir():
        raise KitError("is a folder, not a file", file=target, field=field)
    _check_parents(target, field, probe)
    return target


@contextlib.contextmanager
def atomic_path(target: str | Path, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``target``; on success rename it over ``target``."""
    target = check_out_file(target, field="output", probe=False)  # the mkstemp below is the probe
    made: list[Path] = []
    try:
        made = _make_parents(target.parent)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix or ".tmp", dir=target.parent)
    except OSError as exc:  # named by the output, not by its temporary file
        _remove_empty(made)
        raise KitError(f"cannot write: {exc.strerror}", file=target, field="output") from exc
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp makes 0600; an output gets the usual mode
    done = False
    try:
        yield tmp_path
        with open(tmp_path, "rb") as fh:
            os.fsync(fh.fileno())
        try:
            os.replace(tmp_path, target)
        except OSError as exc:
            raise KitError(f"cannot write: {exc.strerror}", file=target, field="output") from exc
        done = True
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
        if not done:  # a failed write leaves no folder it made
            _remove_empty(made)


def _make_parents(folder: Path) -> list[Path]:
    """``folder.mkdir(parents=True, exist_ok=True)``, returning the folders it made, deepest first."""
    made = [p for p in (folder, *folder.parents) if not p.exists()]
    folder.mkdir(parents=True, exist_ok=True)
    return made


def _remove_empty(folders: list[Path]) -> None:
    """Take away each of ``folders`` (deepest first) that is empty; a folder something else filled stays."""
    for folder in sorted(folders, key=lambda p: -len(p.parts)):
        with contextlib.suppress(OSError):
            folder.rmdir()


def write_bytes(target: str | Path, data: bytes) -> None:
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)


def write_text(target: str | Path, text: str) -> None:
    write_bytes(target, text.encode("utf-8"))


def write_json(target: str | Path, obj: object) -> None:
    write_text(target, json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n")


@contextlib.contextmanager
def atomic_dir(target: str | Path) -> Iterator[Path]:
    """Build a whole output directory in a sibling staging folder, then swap it in.

    Files already in ``target`` that the new build does not write are kept. Before anything in ``target``
    changes, every staged file's place is checked (no folder where a file goes, no file where a folder goes);
    a replacement that fails all the same puts back what it had replaced, so ``target`` holds the old set or
    the new one.
    """
    target = check_out_dir(target)
    made: list[Path] = []
    try:
        made = _make_parents(target.parent)
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    except OSError as exc:
        _remove_empty(made)
        raise KitError(f"cannot write: {exc.strerror}", file=target, field="--out") from exc
    done = False
    try:
        yield staging
        files = sorted(item.relative_to(staging) for item in staging.rglob("*") if item.is_file())
        _check_places(target, files)
        if not target.exists():
            made.append(target)
        target.mkdir(parents=True, exist_ok=True)
        _swap_in(staging, target, files)
        done = True
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if not done:  # a failed run leaves no folder it made: not the output folder, nor a parent of it
            _remove_empty(made)


def _check_places(target: Path, files: list[Path]) -> None:
    """Each staged file can take its place in ``target``: its path there is not a folder, and no file stands
    where one of its folders goes."""
    for rel in files:
        dest = target / rel
        if dest.is_dir():
            raise KitError("a folder is in the way of an output file", file=dest, field="--out")
        for parent in list(rel.parents)[:-1]:  # the folders inside target
            if (target / parent).exists() and not (target / parent).is_dir():
                raise KitError("a file is in the way of an output folder", file=target / parent, field="--out")


def _swap_in(staging: Path, target: Path, files: list[Path]) -> None:
    """Move ``files`` from ``staging`` into ``target``; the old files go to a backup first and come back if
    a move fails."""
    backup = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
    moved: list[Path] = []
    made: list[Path] = []  # folders the new set brought, taken away again on an undo
    try:
        for rel in files:
            dest = target / rel
            made += [p for p in (dest.parent, *dest.parent.parents) if target in p.parents and not p.exists()]
            dest.parent.mkdir(parents=True, exist_ok=True)
            if dest.exists():
                (backup / rel).parent.mkdir(parents=True, exist_ok=True)
                os.replace(dest, backup / rel)
            moved.append(rel)
            os.replace(staging / rel, dest)
    except OSError as exc:
        for rel in moved:  # undo: the new file out, the old one back
            dest = target / rel
            if dest.is_file() and not (staging / rel).exists():
                dest.unlink()
            if (backup / rel).exists():
                os.replace(backup / rel, dest)
        _remove_empty(made)
        raise KitError(f"cannot write: {exc.strerror}; the folder is as it was", file=target,
                       field="--out") from exc
    finally:
        shutil.rmtree(backup, ignore_errors=True)
