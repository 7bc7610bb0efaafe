"""Owner-named temporary entries: ``.<name>.ikpipe-<pid>@<host>.<random>``.

A process killed before it could clean up (``kill -9``, a power cut) leaves them behind, and the
next writer of the same path removes those whose process is gone (:func:`remove_stale`) and says
so in one line.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import sys
import tempfile
from pathlib import Path

_OWNER = re.compile(r"\.ikpipe-(\d+)@([^.]*)\.")


def host_name() -> str:
    """This machine's short host name (what owner-named temporary entries record)."""
    return socket.gethostname().split(".")[0]


def owned_prefix(name: str) -> str:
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
    return Path(tempfile.mkdtemp(prefix=owned_prefix(name), dir=parent))
