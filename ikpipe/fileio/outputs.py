"""Atomic outputs: a file or a staging folder written beside its target and renamed onto it only
on success; a write that fails for lack of space is one IkpipeError. Moving the outputs into place
is a command's last step (:mod:`ikpipe.interrupts`: signals are held during it and ignored after it).
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .. import interrupts
from ..errors import IkpipeError
from ..interrupts import raise_if_interrupted
from .marks import check_path_length, check_replaceable
from .owners import owned_prefix, remove_stale

NO_SPACE = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)
"""errno values of a write that failed for lack of space (disk full, file size limit, quota)."""


def lack_of_space(exc: BaseException) -> int | None:
    """The errno of :data:`NO_SPACE` when ``exc`` (or an exception it was raised from) is a write
    failing for lack of space, else None. h5py reports the C library's errno only in its message (of
    an OSError, or of a RuntimeError when a flush failed)."""
    while exc is not None:
        if isinstance(exc, (OSError, RuntimeError)):
            for code in NO_SPACE:
                if getattr(exc, "errno", None) == code or f"errno = {code}," in str(exc):
                    return code
        exc = exc.__cause__ or exc.__context__
    return None


def _no_space_error(target: Path, code: int) -> IkpipeError:
    return IkpipeError(f"not enough space to write {target} ({os.strerror(code)}: disk full, quota or file size "
                       f"limit); free space on {target.parent.absolute()} or write elsewhere; {target} was not changed")


_staging_depth = [0]
"""How many :func:`staged_outputs` blocks are open: a file written inside one is not yet committed."""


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
    check_path_length(directory)
    if directory.exists() and not directory.is_dir():
        raise IkpipeError(f"output folder {directory} is a file; give a folder")
    existing = next(p for p in (directory, *directory.absolute().parents) if p.exists())
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise IkpipeError(f"cannot create output folder {directory}: {existing} is not a writable folder; "
                          "choose a writable path")


@contextmanager
def atomic_output(path: str | os.PathLike, mark: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only on success.

    On any exception (including KeyboardInterrupt) the temporary file is removed
    and ``path`` is left as it was. The rename is atomic on POSIX because the
    temporary file lives in the same folder. An existing ``path`` is checked first
    (:func:`check_replaceable` with ``mark``). Outside :func:`staged_outputs` the rename
    commits the command's output (:func:`ikpipe.interrupts.finish`).
    """
    target = Path(path)
    check_replaceable(target, mark)
    ensure_writable_dir(target.parent if str(target.parent) else Path("."))
    remove_stale(target.parent, target.name)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=owned_prefix(target.name), suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise IkpipeError(f"cannot write {target}: {exc.strerror}; choose a writable path") from exc
    os.close(fd)
    tmp = Path(tmp_name)
    final = _staging_depth[0] == 0
    try:
        yield tmp
        if final:
            interrupts.hold()
        raise_if_interrupted()   # an interrupt whose exception was discarded must not commit the file
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if final:
            interrupts.release()
        if code := lack_of_space(exc):
            raise _no_space_error(target, code) from exc
        raise
    if final:
        interrupts.finish()


@contextmanager
def new_hdf5(path: str | os.PathLike, **options) -> Iterator:
    """``h5py.File(path, "w", **options)`` for a file :func:`atomic_output` commits or removes: its data
    is flushed inside the block, where a failed write (disk full, ``ulimit -f``) is raised and caught.

    On any exception the file is thrown away, so HDF5's descriptor is first pointed at /dev/null: the
    flushes of its closing then succeed (an error of the closing is dropped, the block's is raised).
    Otherwise they fail again, and HDF5 crashes (SIGSEGV) freeing a dataset whose close failed, after
    one traceback per dataset."""
    import h5py

    h5 = h5py.File(path, "w", **options)
    try:
        yield h5
        h5.flush()   # the same bytes as the flush of close(), but here a failure still reaches the caller
    except BaseException:
        with open(os.devnull, "wb") as sink:
            os.dup2(sink.fileno(), h5.id.get_vfd_handle())
        try:
            h5.close()
        except Exception:   # e.g. /dev/null cannot be truncated: the caller's exception is what counts
            pass
        raise
    h5.close()


def replace_path(src: Path, dst: Path) -> None:
    """Move the finished file or folder ``src`` onto ``dst`` (same file system); an old ``dst`` is
    removed only once ``src`` stands in its place."""
    if dst.is_dir():
        trash = Path(tempfile.mkdtemp(prefix=f".old{owned_prefix(dst.name)}", dir=dst.parent))
        dst.rename(trash / dst.name)
        src.rename(dst)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(src, dst)


@contextmanager
def staged_outputs(out: str | os.PathLike, *, whole: bool = False, marks: dict[str, str] | None = None,
                   mark: str | None = None) -> Iterator[Path]:
    """Yield an empty staging folder beside ``out``; when the block succeeds, move each file and
    folder written into it onto ``out/<name>`` (creating ``out``). On any exception the staging
    folder is removed and nothing under ``out`` changes, so a failed stage leaves no artifacts.

    ``whole``: the staging folder replaces ``out`` itself, so a file of the old ``out`` that the block
    did not write is gone too (for a folder that is one stage's output as a whole, e.g. an
    evaluation: no old file may pass for part of the new result).

    ``out`` (if it exists) and its parent are checked for writability on entry, before any work, and
    so are what the block will replace (:func:`check_replaceable`): with ``whole``, ``out`` itself
    (kind ``mark``), else each ``out/<name>`` of ``marks`` (name → kind).

    The move is the command's last step (:func:`ikpipe.interrupts.finish`): signals are held from its
    start (or from the end of the MLflow run just before it) and ignored once it is done.
    """
    out = Path(out)
    if whole:
        check_replaceable(out, mark)
    else:
        for name, kind in (marks or {}).items():
            check_replaceable(out / name, kind)
    ensure_writable_dir(out.parent)
    if out.exists():
        ensure_writable_dir(out)
        remove_stale(out)   # the old folders a killed move left inside
    remove_stale(out.parent, out.name)
    try:
        staging = Path(tempfile.mkdtemp(prefix=owned_prefix(out.name), dir=out.parent))
    except OSError as exc:   # e.g. a pseudo file system that allows no new entries
        raise IkpipeError(f"cannot create files in {out.parent}: {exc.strerror}; choose a writable path") from None
    try:
        _staging_depth[0] += 1
        try:
            yield staging
        finally:
            _staging_depth[0] -= 1
        interrupts.hold()
        raise_if_interrupted()
        if whole:
            os.chmod(staging, 0o755)   # mkdtemp's 0700 would become the output folder's mode
            replace_path(staging, out)
        else:
            ensure_writable_dir(out)
            for entry in sorted(staging.iterdir()):
                replace_path(entry, out / entry.name)
    except BaseException as exc:
        interrupts.release()
        if isinstance(exc, OSError) and (code := lack_of_space(exc)):
            raise _no_space_error(out, code) from exc
        raise
    else:
        interrupts.finish()
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def write_text_atomic(path: str | os.PathLike, text: str, mark: str | None = None) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (an existing ``path``: see :func:`atomic_output`)."""
    with atomic_output(path, mark) as tmp:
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
