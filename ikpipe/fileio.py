"""Atomic file output and content hashing shared by every stage.

DVC reruns a stage when an output's bytes change, and a crash must never leave
a half-written file where a later stage (or a rerun) would read it, so every
writer in ikpipe goes through :func:`atomic_output`.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import IkpipeError


def ensure_writable_dir(directory: Path) -> Path:
    """Create ``directory`` (and parents) or raise IkpipeError saying why it cannot be."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise IkpipeError(f"cannot create output folder {directory}: {exc.strerror}; choose a writable path") from exc
    if not os.access(directory, os.W_OK):
        raise IkpipeError(f"output folder {directory} is not writable; choose a writable path")
    return directory


@contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only on success.

    On any exception (including KeyboardInterrupt) the temporary file is removed
    and ``path`` is left as it was. The rename is atomic on POSIX because the
    temporary file lives in the same folder.
    """
    target = Path(path)
    if target.is_dir():
        raise IkpipeError(f"output path {target} is a folder; give a file name")
    ensure_writable_dir(target.parent if str(target.parent) else Path("."))
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise IkpipeError(f"cannot write {target}: {exc.strerror}; choose a writable path") from exc
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def replace_path(src: Path, dst: Path) -> None:
    """Move the finished file or folder ``src`` onto ``dst`` (same file system); an old ``dst`` is
    removed only once ``src`` stands in its place."""
    if dst.is_dir():
        trash = Path(tempfile.mkdtemp(prefix=f".old-{dst.name}.", dir=dst.parent))
        dst.rename(trash / dst.name)
        src.rename(dst)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(src, dst)


@contextmanager
def staged_outputs(out: str | os.PathLike) -> Iterator[Path]:
    """Yield an empty staging folder beside ``out``; when the block succeeds, move each file and
    folder written into it onto ``out/<name>`` (creating ``out``). On any exception the staging
    folder is removed and nothing under ``out`` changes, so a failed stage leaves no artifacts.

    ``out`` (if it exists) and its parent are checked for writability on entry, before any work.
    """
    out = Path(out)
    ensure_writable_dir(out.parent)
    if out.exists():
        ensure_writable_dir(out)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        yield staging
        ensure_writable_dir(out)
        for entry in sorted(staging.iterdir()):
            replace_path(entry, out / entry.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json_atomic(path: str | os.PathLike, obj) -> None:
    """Write ``obj`` as sorted, indented JSON to ``path`` atomically (stable bytes for DVC)."""
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def file_sha256(path: str | os.PathLike, block: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes: the dataset hash models record."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(block):
            digest.update(chunk)
    return digest.hexdigest()
