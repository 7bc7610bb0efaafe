"""Atomic file output and content hashing shared by every stage.

DVC reruns a stage when an output's bytes change, and a crash must never leave
a half-written file where a later stage (or a rerun) would read it, so every
writer in ikpipe goes through :func:`atomic_output`.

Temporary files and staging folders are named after their owner,
``.<name>.ikpipe-<pid>@<host>.<random>``: a process killed before it could clean up
(``kill -9``, a power cut) leaves them behind, and the next writer of the same path
removes those whose process is gone (:func:`remove_stale`) and says so in one line.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import shutil
import signal
import socket
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import IkpipeError
from .interrupts import raise_if_interrupted

NO_SPACE = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)
"""errno values of a write that failed for lack of space (disk full, file size limit, quota)."""

_OWNER = re.compile(r"\.ikpipe-(\d+)@([^.]*)\.")


def host_name() -> str:
    """This machine's short host name (what owner-named temporary entries record)."""
    return socket.gethostname().split(".")[0]


def _owned_prefix(name: str) -> str:
    """Prefix of this process's temporary entries for ``name`` (see the module docstring)."""
    return f".{name}.ikpipe-{os.getpid()}@{host_name()}."


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` of this host still runs."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:   # another user's process
        return True
    return True


def remove_stale(folder: Path, name: str | None = None) -> list[Path]:
    """Remove the temporary files and staging folders for ``folder/name`` (None: for any name in
    ``folder``) left by ikpipe processes of this host that no longer run; one line on stderr names
    them. Returns what was removed."""
    removed = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for entry in entries:
        if not entry.name.startswith(".") or name is not None and not entry.name.startswith(
                (f".{name}.ikpipe-", f".old.{name}.ikpipe-")):
            continue
        owner = _OWNER.search(entry.name)
        if owner is None or owner[2] != host_name() or process_alive(int(owner[1])):
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)
        removed.append(entry)
    if removed:
        pids = sorted({int(_OWNER.search(p.name)[1]) for p in removed})
        sys.stderr.write(f"removed {len(removed)} leftover(s) of interrupted ikpipe runs (process "
                         f"{', '.join(map(str, pids))} gone): {', '.join(str(p) for p in removed)}\n")
    return removed


def lack_of_space(exc: BaseException) -> int | None:
    """The errno of :data:`NO_SPACE` when ``exc`` (or an exception it was raised from) is a write
    failing for lack of space, else None. h5py reports the C library's errno only in its message."""
    while exc is not None:
        if isinstance(exc, OSError):
            for code in NO_SPACE:
                if exc.errno == code or f"errno = {code}," in str(exc):
                    return code
        exc = exc.__cause__ or exc.__context__
    return None


def _no_space_error(target: Path, code: int) -> IkpipeError:
    return IkpipeError(f"not enough space to write {target} ({os.strerror(code)}: disk full, quota or file size "
                       f"limit); free space on {target.parent.absolute()} or write elsewhere; {target} was not changed")


@contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT, SIGTERM and SIGHUP (delivered when the block ends), so that an interrupt never
    leaves outputs half moved into place."""
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM, signal.SIGHUP})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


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


def check_can_create(directory: Path) -> None:
    """IkpipeError unless ``directory`` is, or could be created as, a writable folder; creates
    nothing (for a check before any work)."""
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise IkpipeError(f"output folder {directory} is a file; give a folder")
    existing = next(p for p in (directory, *directory.absolute().parents) if p.exists())
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise IkpipeError(f"cannot create output folder {directory}: {existing} is not a writable folder; "
                          "choose a writable path")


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
    remove_stale(target.parent, target.name)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=_owned_prefix(target.name), suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise IkpipeError(f"cannot write {target}: {exc.strerror}; choose a writable path") from exc
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        raise_if_interrupted()   # an interrupt whose exception was discarded must not commit the file
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if code := lack_of_space(exc):
            raise _no_space_error(target, code) from exc
        raise


def replace_path(src: Path, dst: Path) -> None:
    """Move the finished file or folder ``src`` onto ``dst`` (same file system); an old ``dst`` is
    removed only once ``src`` stands in its place."""
    if dst.is_dir():
        trash = Path(tempfile.mkdtemp(prefix=f".old{_owned_prefix(dst.name)}", dir=dst.parent))
        dst.rename(trash / dst.name)
        src.rename(dst)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(src, dst)


@contextmanager
def staged_outputs(out: str | os.PathLike, *, whole: bool = False) -> Iterator[Path]:
    """Yield an empty staging folder beside ``out``; when the block succeeds, move each file and
    folder written into it onto ``out/<name>`` (creating ``out``). On any exception the staging
    folder is removed and nothing under ``out`` changes, so a failed stage leaves no artifacts.

    ``whole``: the staging folder replaces ``out`` itself, so a file of the old ``out`` that the block
    did not write is gone too (for a folder that is one stage's output as a whole, e.g. an
    evaluation: no old file may pass for part of the new result).

    ``out`` (if it exists) and its parent are checked for writability on entry, before any work.
    """
    out = Path(out)
    ensure_writable_dir(out.parent)
    if out.exists():
        ensure_writable_dir(out)
        remove_stale(out)   # the old folders a killed move left inside
    remove_stale(out.parent, out.name)
    try:
        staging = Path(tempfile.mkdtemp(prefix=_owned_prefix(out.name), dir=out.parent))
    except OSError as exc:   # e.g. a pseudo file system that allows no new entries
        raise IkpipeError(f"cannot create files in {out.parent}: {exc.strerror}; choose a writable path") from None
    try:
        yield staging
        raise_if_interrupted()
        if whole:
            os.chmod(staging, 0o755)   # mkdtemp's 0700 would become the output folder's mode
            with _signals_held():
                replace_path(staging, out)
        else:
            ensure_writable_dir(out)
            with _signals_held():
                for entry in sorted(staging.iterdir()):
                    replace_path(entry, out / entry.name)
    except OSError as exc:
        if code := lack_of_space(exc):
            raise _no_space_error(out, code) from exc
        raise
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
