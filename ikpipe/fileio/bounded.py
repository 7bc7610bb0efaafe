"""Bounded reads: every input file is read through these, each kind with a size limit enforced
while reading (a stat alone would not do: /dev/zero and /proc files report size 0), so an endless or
oversized input is one IkpipeError naming the file and the limit instead of a read until memory
runs out.
"""

from __future__ import annotations

import json
import math
import os
import stat
from pathlib import Path

from ..errors import IkpipeError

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


def open_nonblocking(path: Path) -> tuple[int, os.stat_result]:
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
        fd, info = open_nonblocking(path)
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

    from ..resources import check_memory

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
