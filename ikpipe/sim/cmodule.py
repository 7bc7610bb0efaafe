"""An exported C module (``ikpipe export`` / ``export-dls``: ``PREFIX.c`` and ``PREFIX.h``) built as a shared
library with the system compiler and called through ctypes, one configuration per call, as the
controller of the physics loop calls it (:mod:`ikpipe.sim.loop`)."""

from __future__ import annotations

import ctypes
import re
import tempfile
import time
from pathlib import Path

import numpy as np

from ..errors import IkpipeError
from ..export.cbuild import CFLAGS, build
from ..export.verify import VerificationError

SHARED_FLAGS = (*CFLAGS, "-shared", "-fPIC")
"""The flags every export compiles cleanly with (its verification's), building a shared library."""


class CModule:
    """``PREFIX_pinv`` of the C export in ``folder``, loaded from a shared library built in a temporary
    folder. :meth:`pinv` fills ``out (dof, task)`` and returns (status, compute time in ns)."""

    def __init__(self, folder: str | Path):
        folder = Path(folder)
        headers = sorted(folder.glob("*.h"))
        if len(headers) != 1 or not (folder / f"{headers[0].stem}.c").is_file():
            raise IkpipeError(f"{folder} is not a C export (one PREFIX.h beside its PREFIX.c); give the c/ "
                              "folder `ikpipe export` or `ikpipe export-dls` wrote")
        self.prefix = headers[0].stem
        header = headers[0].read_text(encoding="utf-8")
        sizes = {key: re.search(rf"#define {self.prefix.upper()}_{key} (\d+)", header) for key in ("DOF", "TASK")}
        if not all(sizes.values()):
            raise IkpipeError(f"{headers[0]} defines no {self.prefix.upper()}_DOF / _TASK; re-export the model")
        self.dof, self.task = (int(sizes[key].group(1)) for key in ("DOF", "TASK"))
        self._tmp = tempfile.TemporaryDirectory(prefix="ikpipe-sim-")
        sources = {name: (folder / name).read_text(encoding="utf-8") for name in (f"{self.prefix}.c", headers[0].name)}
        try:
            library = build(sources, Path(self._tmp.name), f"lib{self.prefix}.so", SHARED_FLAGS)
        except VerificationError as exc:   # here the folder is the input: a bad one is the user's to fix
            raise IkpipeError(f"the C module in {folder} does not build as a shared library ({exc}); re-export "
                              "the model") from None
        self._lib = ctypes.CDLL(str(library))
        self._pinv = getattr(self._lib, f"{self.prefix}_pinv")
        self._pinv.restype = ctypes.c_int
        self._pinv.argtypes = [ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_double)]
        self._q = np.zeros(self.dof)
        self.out = np.zeros((self.dof, self.task))
        self._q_ptr = self._q.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        self._out_ptr = self.out.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    def pinv(self, q: np.ndarray) -> tuple[int, int]:
        """J†(q) into :attr:`out` ``(dof, task)``; returns the module's status and the call's wall time (ns)."""
        self._q[:] = q
        start = time.perf_counter_ns()
        status = self._pinv(self._q_ptr, self._out_ptr)
        return int(status), time.perf_counter_ns() - start

    def close(self) -> None:
        self._tmp.cleanup()
