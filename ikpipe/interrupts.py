"""SIGTERM and SIGHUP (what ``timeout``, CI runners and DVC send to cancel a command) turned into an
exception, so every ``finally`` and context manager on the way out runs: temporary files and
staging folders are removed (:mod:`ikpipe.fileio`) and the MLflow run is ended KILLED.

The CLI installs the handlers once for every command (:func:`install`). Python discards an exception
raised where it cannot propagate (a weakref callback or ``__del__``, e.g. during h5py's garbage
collection), so the signal is also recorded: :func:`raise_if_interrupted` raises it again where outputs
would be committed (:mod:`ikpipe.fileio`) and when the command returns.
"""

from __future__ import annotations

import os
import signal
import sys

SIGNALS = (signal.SIGTERM, signal.SIGHUP)


class Interrupted(SystemExit):
    """Raised in the main thread when a signal of :data:`SIGNALS` arrives.

    A SystemExit, not an Exception: ``except Exception`` handlers let it through, and Python
    exits with its code, 128 + the signal number (the shell's convention), without a traceback.
    """

    def __init__(self, signum: int):
        super().__init__(128 + signum)
        self.signum = signum
        self.name = signal.Signals(signum).name


_received: list[int] = []
"""The signals received so far (the first one counts)."""


def raise_if_interrupted() -> None:
    """Raise :class:`Interrupted` again if a signal arrived, even where its first raise was discarded."""
    if _received:
        raise Interrupted(_received[0])


def _raise(signum, frame):
    _received.append(signum)
    # a second signal during the cleanup must not interrupt the cleanup itself
    for sig in SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    # os.write, not print: a signal can arrive in the middle of a buffered write to stderr
    os.write(2, f"interrupted by {signal.Signals(signum).name}: removing partial outputs, "
                f"exit code {128 + signum}\n".encode())
    raise Interrupted(signum)


def _quiet_unraisable(unraisable, default=sys.unraisablehook) -> None:
    # the discarded Interrupted is raised again later (raise_if_interrupted): print nothing for it
    if not isinstance(unraisable.exc_value, Interrupted):
        default(unraisable)


def install() -> None:
    """Raise :class:`Interrupted` on SIGTERM and SIGHUP (main thread only, as Python requires)."""
    sys.unraisablehook = _quiet_unraisable
    for sig in SIGNALS:
        signal.signal(sig, _raise)
