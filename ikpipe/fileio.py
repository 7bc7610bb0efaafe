"""Atomic file output and content hashing shared by every stage.

DVC reruns a stage when an output's bytes change, and a crash must never leave
a half-written file where a later stage (or a rerun) would read it, so every
writer in ikpipe goes through :func:`atomic_output`.

Temporary files and staging folders are named after their owner,
``.<name>.ikpipe-<pid>@<host>.<random>``: a process killed before it could clean up
(``kill -9``, a power cut) leaves them behind, and the next writer of the same path
removes those whose process is gone (:func:`remove_stale`) and says so in one line.

ikpipe replaces only what it wrote itself: an existing output must bear the mark of its kind
(:data:`MARKS`, e.g. a dataset's HDF5 attribute ``format``), checked before any work
(:func:`check_replaceable`); ``--force`` (:func:`forced`) waives the mark, never the rule that only a
regular file (or, for a folder output, a folder) is replaced: a device, FIFO or socket never is.

Moving the outputs into place is a command's last step (:mod:`ikpipe.interrupts`: signals are held
during it and ignored after it).
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import re
import shutil
import socket
import stat
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

from . import interrupts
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


def owned_folder(parent: Path, name: str) -> Path:
    """A new folder ``parent/.<name>.ikpipe-<pid>@<host>.<random>`` of this process, once the folders
    of that name that processes now gone left in ``parent`` are removed (:func:`remove_stale`)."""
    remove_stale(parent, name)
    return Path(tempfile.mkdtemp(prefix=_owned_prefix(name), dir=parent))


# -- bounded reads ----------------------------------------------------------------------------------
# Every input file is read through these, each kind with a size limit enforced while reading (a
# stat alone would not do: /dev/zero and /proc files report size 0), so an endless or oversized input
# is one IkpipeError naming the file and the limit instead of a read until memory runs out.

MAX_JSON_BYTES = 64_000_000
"""Largest JSON file read (bytes): a model.json with every fuzzy rule of the largest GA tables, or an
evaluation's metrics.json of 10,000 suite paths, is a few MB; 64 MB leaves a wide margin."""

MAX_HDF5_ATTRIBUTE_BYTES = 4_000_000
"""Most bytes the attributes of one HDF5 file (dataset or DLS reference) may hold: the robot file
(at most 1 MB, :data:`ikpipe.yamlio.MAX_BYTES`), the region's JSON and a few numbers, with room for
HDF5's 4 kB heap collections."""

MAX_NPZ_MEMBER_BYTES = 1 << 35
"""Largest array of a model's arrays.npz (bytes, 32 GiB): a GRNN keeps its training set, 10⁷
samples of a 7-joint, 6-row arm are 4.5 GB; the available memory is checked as well."""

_NODE_KINDS = ((stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"), (stat.S_ISFIFO, "named pipe"),
               (stat.S_ISSOCK, "socket"))


def _not_regular(path: Path, mode: int, what: str, kind: str, limit: int | None) -> IkpipeError:
    if stat.S_ISDIR(mode):
        return IkpipeError(f"{what} {path} is a folder; give {kind}")
    node = next((name for test, name in _NODE_KINDS if test(mode)), "special file")
    size = "" if limit is None else f" of at most {limit:,} bytes"
    return IkpipeError(f"{what} {path} is a {node}, not a regular file (its reading might never end); "
                       f"give a regular file{size}")


def _too_large(path: Path, size: int | None, what: str, limit: int) -> IkpipeError:
    told = f"{size:,} bytes" if size is not None else f"more than {limit:,} bytes"
    return IkpipeError(f"{what} {path}: {told}, more than the {limit:,} allowed; give a smaller file")


def check_regular_file(path: str | os.PathLike, what: str, limit: int | None, *, kind: str,
                       missing: str = "give an existing file") -> Path:
    """``path`` when it is a regular file (symbolic links followed) of at most ``limit`` bytes (None:
    any size; the reader bounds what it reads), for readers that open it themselves (h5py, zipfile);
    IkpipeError otherwise: missing (``missing`` is the advice), a folder, a device, a pipe or a socket.
    ``what`` names it and ``kind`` says what it should be in messages, e.g. "dataset", "an HDF5 file"."""
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        raise IkpipeError(f"{what} {path} does not exist; {missing}") from None
    except OSError as exc:
        raise IkpipeError(f"cannot read {what} {path}: {exc.strerror}; give {kind} that can be read") from None
    if not stat.S_ISREG(info.st_mode):
        raise _not_regular(path, info.st_mode, what, kind, limit)
    if limit is not None and info.st_size > limit:
        raise _too_large(path, info.st_size, what, limit)
    return path


def _open_nonblocking(path: Path) -> tuple[int, os.stat_result]:
    """A read-only descriptor of ``path`` and its fstat, opened without blocking (a named pipe must
    not wait for a writer; the caller refuses it by the stat)."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
    try:
        return fd, os.fstat(fd)
    except BaseException:
        os.close(fd)
        raise


def read_bounded(path: str | os.PathLike, what: str, limit: int, *, kind: str,
                 missing: str = "give an existing file") -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them: opened without blocking and
    checked to be regular on the open file (no race with a swapped path), then at most ``limit + 1``
    bytes read, so that a file longer than its stat says (e.g. under /proc) is refused too.
    IkpipeError as :func:`check_regular_file` says, or when longer than ``limit``."""
    path = Path(path)
    try:
        fd, info = _open_nonblocking(path)
    except FileNotFoundError:
        raise IkpipeError(f"{what} {path} does not exist; {missing}") from None
    except OSError as exc:
        raise IkpipeError(f"cannot read {what} {path}: {exc.strerror}; give {kind} that can be read") from None
    try:
        if not stat.S_ISREG(info.st_mode):   # checked before fdopen, which refuses a folder with its own error
            raise _not_regular(path, info.st_mode, what, kind, limit)
        if info.st_size > limit:
            raise _too_large(path, info.st_size, what, limit)
        file = os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
    with file:
        try:
            data = file.read(limit + 1)
        except OSError as exc:
            raise IkpipeError(f"cannot read {what} {path}: {exc.strerror}; give {kind} that can be read") from None
    if len(data) > limit:
        raise _too_large(path, None, what, limit)
    return data


def read_text_bounded(path: str | os.PathLike, what: str, limit: int, *, kind: str,
                      missing: str = "give an existing file") -> str:
    """:func:`read_bounded` decoded as UTF-8 (IkpipeError for a file that is no UTF-8 text)."""
    try:
        return read_bounded(path, what, limit, kind=kind, missing=missing).decode("utf-8")
    except UnicodeDecodeError:
        raise IkpipeError(f"{what} {path} is not a text (UTF-8) file; give {kind}") from None


def load_json_bounded(path: str | os.PathLike, what: str, advice: str, *, limit: int | None = None,
                      missing: str = "give an existing file"):
    """The JSON document in ``path`` read by :func:`read_text_bounded` (at most ``limit`` bytes, default
    :data:`MAX_JSON_BYTES`); IkpipeError saying ``advice`` (what to do) when it is not valid JSON or
    nests too deeply for the parser."""
    limit = MAX_JSON_BYTES if limit is None else limit
    text = read_text_bounded(path, what, limit, kind="a JSON file", missing=missing)
    try:
        return json.loads(text)
    except ValueError as exc:
        raise IkpipeError(f"{what} {path} is not valid JSON ({exc}); {advice}") from None
    except RecursionError:
        raise IkpipeError(f"{what} {path} nests too deeply to be read; {advice}") from None


def check_hdf5_attributes(h5, path: str | os.PathLike, what: str, advice: str, limit: int | None = None) -> None:
    """IkpipeError when the attributes of the open h5py file ``h5`` may hold more than ``limit`` bytes,
    checked before any is read: HDF5 reads a variable-length string whole and reports only its 16-byte
    reference as its size, so the bound is every stored attribute's size plus the bytes of the file that
    none of its objects (headers, indexes, array data) accounts for, where such strings live. ``limit``
    defaults to :data:`MAX_HDF5_ATTRIBUTE_BYTES`."""
    import h5py

    limit = MAX_HDF5_ATTRIBUTE_BYTES if limit is None else limit
    counted, attributes = h5.id.get_freespace(), 0

    def add(obj) -> None:
        nonlocal counted, attributes
        info = h5py.h5o.get_info(obj.id)
        counted += (info.hdr.space.total + info.meta_size.obj.index_size + info.meta_size.obj.heap_size
                    + info.meta_size.attr.index_size + info.meta_size.attr.heap_size)
        if isinstance(obj, h5py.Dataset):
            counted += obj.id.get_storage_size()
        attributes += sum(obj.attrs.get_id(name).get_storage_size() for name in obj.attrs)

    add(h5)
    h5.visititems(lambda name, obj: add(obj))
    held = attributes + max(h5.id.get_filesize() - counted, 0)
    if held > limit:
        raise IkpipeError(f"{what} {path}: its attributes may hold {held:,} bytes, more than the {limit:,} "
                          f"allowed; {advice}")


def check_npz_members(path: str | os.PathLike, what: str, advice: str, limit: int | None = None) -> None:
    """IkpipeError unless every member of the .npz file ``path`` declares (in the zip directory and in
    its .npy header) at most ``limit`` bytes (default :data:`MAX_NPZ_MEMBER_BYTES`), the header's array
    fits in the member, and all of them fit in the available memory: checked before ``np.load``
    allocates what a header claims."""
    import zipfile

    import numpy as np

    from .resources import check_memory

    limit = MAX_NPZ_MEMBER_BYTES if limit is None else limit
    path = check_regular_file(path, what, None, kind="an npz file", missing=advice)
    total = 0
    try:
        with zipfile.ZipFile(path) as archive:
            for member in archive.infolist():
                if member.file_size > limit:
                    raise IkpipeError(f"{what} {path}: member {member.filename} declares {member.file_size:,} "
                                      f"bytes, more than the {limit:,} allowed; {advice}")
                with archive.open(member) as npy:
                    version = np.lib.format.read_magic(npy)
                    shape, _, dtype = (np.lib.format.read_array_header_1_0(npy) if version == (1, 0) else
                                       np.lib.format.read_array_header_2_0(npy))
                    header = npy.tell()
                nbytes = math.prod(shape) * dtype.itemsize
                if nbytes > member.file_size - header:
                    raise IkpipeError(f"{what} {path}: member {member.filename} claims an array of {nbytes:,} "
                                      f"bytes {shape} in {member.file_size:,}; {advice}")
                total += nbytes
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise IkpipeError(f"{what} {path} is not a readable npz file ({exc}); {advice}") from None
    check_memory(total, f"reading {what} {path}", advice)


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


MARK_BYTES = 64 << 20
"""Most bytes of an existing file read to find ikpipe's mark (a larger one bears none)."""


def _head(path: Path, size: int) -> bytes:
    """The first ``size`` bytes of the regular file ``path``; OSError for any other kind (a named pipe
    is opened without blocking and refused, not waited on)."""
    fd, info = _open_nonblocking(path)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        raise OSError(errno.EINVAL, "not a regular file", str(path))
    with os.fdopen(fd, "rb") as fh:
        return fh.read(size)


def _json_object(path: Path) -> dict | None:
    try:
        if path.stat().st_size > MARK_BYTES:
            return None
        doc = json.loads(_head(path, MARK_BYTES))
    except (OSError, ValueError, RecursionError):
        return None
    return doc if isinstance(doc, dict) else None


def _starts_with(*prefixes: bytes) -> Callable[[Path], bool]:
    def test(path: Path) -> bool:
        try:
            return _head(path, max(map(len, prefixes))).startswith(prefixes)
        except OSError:
            return False
    return test


def _hdf5_format(path: Path) -> object:
    if not _starts_with(b"\x89HDF\r\n\x1a\n")(path):
        return None
    import h5py
    try:
        with h5py.File(path, "r") as h5:
            return h5.attrs.get("format")
    except Exception:   # a damaged file bears no mark
        return None


def _has_keys(*keys: str) -> Callable[[Path], bool]:
    return lambda path: (doc := _json_object(path)) is not None and all(k in doc for k in keys)


def _report_summary(path: Path) -> bool:
    doc = _json_object(path)
    return doc is not None and all(key.count("/") == 1 and isinstance(metrics, dict) for key, metrics in doc.items())


def _model_folder(path: Path) -> bool:
    return (_json_object(path / "model.json") or {}).get("format") == "ikpipe-model"


def _export_folder(path: Path) -> bool:
    doc = _json_object(path / "verification.json") or {}
    return doc.get("format") == path.name and isinstance(doc.get("files"), list)


def _evaluation_folder(path: Path) -> bool:
    try:
        if not any(path.iterdir()):
            return True
    except OSError:
        return False
    return _has_keys("robot", "family", "trajectories")(path / "eval.json")


class Mark(NamedTuple):
    """How an output ikpipe wrote is told from any other file: ``what`` it is (for messages), whether it
    is a folder, and the ``test`` of an existing path."""
    what: str
    folder: bool
    test: Callable[[Path], bool]


MARKS = {
    "dataset": Mark("an ikpipe dataset (HDF5 attribute format=ikpipe-dataset)", False,
                    lambda path: _hdf5_format(path) == "ikpipe-dataset"),
    "robot file": Mark("a robot file ikpipe wrote (first line '# converted by ikpipe' or '# written by ikpipe')",
                       False, _starts_with(b"# converted by ikpipe", b"# written by ikpipe")),
    "sweep result": Mark("a params file `ikpipe sweep` wrote (first line '# ikpipe sweep')", False,
                         _starts_with(b"# ikpipe sweep ")),
    "figure": Mark("a figure ikpipe wrote (a PNG image)", False, _starts_with(b"\x89PNG\r\n\x1a\n")),
    "report": Mark("an ikpipe report (first line '# ikpipe evaluation report')", False,
                   _starts_with(b"# ikpipe evaluation report")),
    "report summary": Mark("an ikpipe report summary (JSON mapping each robot/family to its metrics)", False,
                           _report_summary),
    "train metrics": Mark("train metrics ikpipe wrote (JSON with family, robot, dataset_hash)", False,
                          _has_keys("family", "robot", "dataset_hash")),
    "run record": Mark("an MLflow run record ikpipe wrote (JSON with run_id)", False, _has_keys("run_id")),
    "model": Mark("a model folder ikpipe wrote (model.json of format ikpipe-model)", True, _model_folder),
    "export": Mark("an export folder ikpipe wrote (verification.json naming its format)", True, _export_folder),
    "evaluation": Mark("an evaluation folder ikpipe wrote (eval.json), or an empty folder", True, _evaluation_folder),
}
"""The kinds of output ikpipe replaces, each with its mark."""

_force = {"on": False}


@contextmanager
def forced(force: bool) -> Iterator[None]:
    """Within the block, with ``force``, an existing output without ikpipe's mark is replaced too
    (``--force``)."""
    before, _force["on"] = _force["on"], bool(force)
    try:
        yield
    finally:
        _force["on"] = before


def _kind_of(mode: int) -> str:
    for test, name in ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder")):
        if test(mode):
            return name
    return "not a regular file"


NAME_MAX, PATH_MAX = 255, 4096
"""Linux's limits on one name and a whole path (bytes); beyond them every call fails with ENAMETOOLONG."""


def check_path_length(path: str | os.PathLike) -> None:
    """IkpipeError if the output ``path``, a name in it or the name of its temporary entry (a prefix of
    this process's, :func:`_owned_prefix`, and a random suffix) is longer than the file system takes,
    so that a long name is refused before any work rather than at the first write after it."""
    absolute = os.path.abspath(path)
    if len(os.fsencode(absolute)) >= PATH_MAX - NAME_MAX:
        raise IkpipeError(f"output path {str(path)[:60]}… is {len(os.fsencode(absolute)):,} bytes long; give one "
                          f"shorter than {PATH_MAX - NAME_MAX:,} bytes")
    names = Path(absolute).parts[1:]
    longest = max(names, key=lambda name: len(os.fsencode(name)), default="")
    room = NAME_MAX - len(os.fsencode(_owned_prefix(""))) - 16
    if names and len(os.fsencode(names[-1])) > room or len(os.fsencode(longest)) > NAME_MAX:
        raise IkpipeError(f"output path {str(path)[:60]}… has a name of {len(os.fsencode(longest)):,} bytes; give "
                          f"names of at most {room} bytes")


def check_replaceable(path: str | os.PathLike, mark: str | None) -> None:
    """IkpipeError unless ``path`` is new or may be replaced by an output of kind ``mark`` (a key of
    :data:`MARKS`; None: any regular file): a regular file (a folder for a folder kind) bearing that
    kind's mark, an empty regular file, or either without the mark under ``--force``. A device, FIFO
    or socket is never replaced."""
    path = Path(path)
    check_path_length(path)
    try:
        info = os.stat(path)   # a symbolic link: what it points to (the link itself is replaced)
    except (FileNotFoundError, NotADirectoryError):
        return
    except OSError:
        return   # what cannot be looked at is reported by the write itself
    mode = info.st_mode
    kind = MARKS[mark] if mark is not None else None
    folder = kind is not None and kind.folder
    if (stat.S_ISDIR(mode) if folder else stat.S_ISREG(mode)) is False:
        if not folder and stat.S_ISDIR(mode):
            raise IkpipeError(f"output path {path} is a folder; give a file name")
        wanted = "folder" if folder else "regular file"
        raise IkpipeError(f"output path {path} exists and is {_kind_of(mode)}; ikpipe replaces only a {wanted} "
                          "it wrote: give another path")
    # an empty file (e.g. made by mktemp to name the output) holds nothing to lose
    if kind is None or _force["on"] or (not folder and info.st_size == 0) or kind.test(path):
        return
    raise IkpipeError(f"output path {path} exists and is not {kind.what}; ikpipe replaces only what it wrote: "
                      "give another path, remove it, or pass --force to overwrite it")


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
        fd, tmp_name = tempfile.mkstemp(prefix=_owned_prefix(target.name), suffix=".tmp", dir=target.parent)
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
        trash = Path(tempfile.mkdtemp(prefix=f".old{_owned_prefix(dst.name)}", dir=dst.parent))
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
        staging = Path(tempfile.mkdtemp(prefix=_owned_prefix(out.name), dir=out.parent))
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
