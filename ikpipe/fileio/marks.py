"""ikpipe replaces only what it wrote itself: an existing output must bear the mark of its kind
(:data:`MARKS`, e.g. a dataset's HDF5 attribute ``format``), checked before any work
(:func:`check_replaceable`); ``--force`` (:func:`forced`) waives the mark, never the rule that only a
regular file (or, for a folder output, a folder) is replaced: a device, FIFO or socket never is.
"""

from __future__ import annotations

import errno
import json
import os
import stat
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

from ..errors import IkpipeError
from .bounded import open_nonblocking
from .owners import owned_prefix

MARK_BYTES = 64 << 20
"""Most bytes of an existing file read to find ikpipe's mark (a larger one bears none)."""


def _head(path: Path, size: int) -> bytes:
    """The first ``size`` bytes of the regular file ``path``; OSError for any other kind (a named pipe
    is opened without blocking and refused, not waited on)."""
    fd, info = open_nonblocking(path)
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


def _empty_or(test: Callable[[Path], bool]) -> Callable[[Path], bool]:
    """A folder's mark: ``test`` of the folder, or no entries at all (``dvc repro`` removes a stage's outputs
    before it runs and leaves the folder that held them)."""
    def check(path: Path) -> bool:
        try:
            if not any(path.iterdir()):
                return True
        except OSError:
            return False
        return test(path)
    return check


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
    "evaluation": Mark("an evaluation folder ikpipe wrote (eval.json), or an empty folder", True,
                       _empty_or(lambda path: _has_keys("robot", "family", "trajectories")(path / "eval.json"))),
    "simulation": Mark("a simulation folder ikpipe wrote (sim.json of format ikpipe-sim), or an empty folder", True,
                       _empty_or(lambda path: (_json_object(path / "sim.json") or {}).get("format") == "ikpipe-sim")),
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
    room = NAME_MAX - len(os.fsencode(owned_prefix(""))) - 16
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
