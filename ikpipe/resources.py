"""Resource bounds checked before allocating: free disk space and available memory.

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
    where that is unknown (then memory is not checked)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_memory(nbytes: float, what: str, fix: str) -> None:
    """IkpipeError when ``what`` needs more than the available memory (``nbytes``); ``fix`` says
    how to need less."""
    free = available_memory()
    if free is not None and nbytes > free and not _ignored():
        raise IkpipeError(f"{what} needs about {human(nbytes)} of memory, but {human(free)} is available; "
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
