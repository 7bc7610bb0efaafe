"""Resource bounds checked before allocating: free disk space and available memory (the machine's, or
the room under the process's address-space limit, ``ulimit -v``, when that is smaller).

A request that would not fit is refused with an IkpipeError giving both numbers, before any file
or MLflow run is made. The estimates are lower bounds of what the work needs; when they are wrong
for a machine (e.g. a compressing file system, memory that overcommits on purpose), set
``IKPIPE_IGNORE_RESOURCE_LIMITS=1`` to skip the checks.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from .errors import IkpipeError

OVERRIDE = "IKPIPE_IGNORE_RESOURCE_LIMITS"
"""Environment variable that skips every check of this module when set to 1."""


def _ignored() -> bool:
    return os.environ.get(OVERRIDE, "") == "1"


UNITS = ("B", "kB", "MB", "GB", "TB", "PB")


def human(nbytes: float) -> str:
    """``nbytes`` as ``"1.5 GB"`` (powers of 1000, three significant digits)."""
    k = 0
    while nbytes >= 1000 and k < len(UNITS) - 1:
        nbytes, k = nbytes / 1000, k + 1
    return f"{nbytes:.3g} {UNITS[k]}"


def available_memory() -> int | None:
    """Bytes the kernel can give without swapping (``MemAvailable`` of /proc/meminfo), or None
    where that is unknown (then only an address-space limit is checked, :func:`address_space_room`)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def address_space_room() -> tuple[int, int] | None:
    """(bytes this process may still map, its address-space limit) under ``RLIMIT_AS`` (``ulimit -v``),
    or None when no such limit is set. The limit counts the process's whole virtual size (/proc/self/statm),
    so the room is the limit minus that; where the size is unknown, the limit alone."""
    try:
        import resource
    except ImportError:   # no such limits on this system
        return None
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY or soft < 0:
        return None
    try:
        with open("/proc/self/statm", encoding="ascii") as fh:
            used = int(fh.read(200).split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        used = 0
    return max(soft - used, 0), soft


def check_memory(nbytes: float, what: str, fix: str) -> None:
    """IkpipeError when ``what`` needs more than the available memory (``nbytes``): the smaller of the
    machine's available memory and the room under the process's address-space limit; ``fix`` says
    how to need less."""
    if _ignored():
        return
    free, why = available_memory(), ""
    room = address_space_room()
    if room is not None and (free is None or room[0] < free):
        # an allocation beyond the limit fails however much memory the machine has free
        free, why = room[0], f" under this process's address-space limit (ulimit -v) of {human(room[1])}"
    if free is not None and nbytes > free:
        raise IkpipeError(f"{what} needs about {human(nbytes)} of memory, but {human(free)} is available{why}; "
                          f"{fix} (or set {OVERRIDE}=1 to try anyway)")


def check_disk(folder: str | os.PathLike, nbytes: float, what: str, fix: str) -> None:
    """IkpipeError when writing ``nbytes`` for ``what`` into ``folder`` (or the nearest existing
    parent) would not fit in its file system's free space; ``fix`` says how to need less."""
    folder = Path(folder).absolute()
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    free = shutil.disk_usage(folder).free
    if nbytes > free and not _ignored():
        raise IkpipeError(f"{what} needs about {human(nbytes)} of disk, but {folder} has {human(free)} free; "
                          f"{fix} (or set {OVERRIDE}=1 to try anyway)")
