"""SIGTERM and SIGHUP (what ``timeout``, CI runners and DVC send to cancel a command) turned into an
exception, so every ``finally`` and context manager on the way out runs: temporary files and
staging folders are removed (:mod:`ikpipe.fileio`) and the MLflow run is ended KILLED.

The CLI installs the handlers once for every command (:func:`install`). Python discards an exception
raised where it cannot propagate (a weakref callback or ``__del__``, e.g. during h5py's garbage
collection), so the signal is also recorded: :func:`raise_if_interrupted` raises it again where outputs
would be committed (:mod:`ikpipe.fileio`) and when the command returns.

A command's last step, moving its outputs into place (and ending its MLflow run just before), runs
with the signals held (:func:`hold`, :func:`release`, :func:`finish`); once it is done, the command's work is complete
and a signal then, or one held until then, is ignored: the command exits 0 with its output in place
and its run FINISHED, never 128 + the signal with both done.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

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


_state: dict = {"held": False, "pending": None, "done": False}
"""``held``: a signal is recorded in ``pending`` (the first one), not raised; ``done``: the command's
outputs are committed, a signal is ignored. Held in Python, not with a signal mask: a signal sent to
the process may reach any of its threads, whose masks differ, but its handler runs in the main thread."""


def hold() -> None:
    """Hold the signals (SIGINT too) until :func:`release` or :func:`finish`."""
    _state["held"] = True


def release() -> None:
    """Stop holding the signals; one that arrived meanwhile is raised now, as on its arrival."""
    pending = _state["pending"]
    _state.update(held=False, pending=None)
    if pending is not None and not _state["done"]:
        _handle(pending)


@contextmanager
def held() -> Iterator[None]:
    """Hold the signals within the block (:func:`hold`, then :func:`release`); inside a hold already
    open, that hold goes on."""
    if _state["held"]:
        yield
        return
    hold()
    try:
        yield
    finally:
        release()


EXIT_GRACE_S = 10.0
"""How long Python's shutdown may take after an interrupted command before the process ends anyway."""


def exit_within(code: int, seconds: float = EXIT_GRACE_S) -> None:
    """End the process with ``code`` if it is still alive ``seconds`` from now (a daemon thread:
    it runs on while Python's shutdown waits for the others). A library's pool worker started as
    the signal arrived (the exception cut ``ThreadPoolExecutor``'s registration of it short) never
    gets its stop message, and the shutdown would wait for it forever."""
    def end() -> None:
        time.sleep(seconds)
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):   # closed, or a broken pipe: nothing more to say
                pass
        os._exit(code)

    threading.Thread(target=end, name="ikpipe-exit-grace", daemon=True).start()


def finish() -> None:
    """The command's outputs are committed: from now on a signal is ignored (one held is dropped), so
    that the command ends as done. Ignored by the OS too: Python's shutdown puts the default action
    (death by the signal) back in place of its handlers, but leaves SIG_IGN."""
    _state.update(done=True, held=False, pending=None)
    if threading.current_thread() is threading.main_thread():
        for sig in (*SIGNALS, signal.SIGINT):
            signal.signal(sig, signal.SIG_IGN)


def received() -> str | None:
    """The name of the first signal of :data:`SIGNALS` received so far (``"SIGTERM"``), or None."""
    return signal.Signals(_received[0]).name if _received else None


def raise_if_interrupted() -> None:
    """Raise :class:`Interrupted` again if a signal arrived, even where its first raise was discarded."""
    if _received:
        raise Interrupted(_received[0])


def _deferred(signum) -> bool:
    """Whether the signal ``signum`` is held or ignored now (see :data:`_state`)."""
    if _state["held"] and _state["pending"] is None:
        _state["pending"] = signum
    return _state["held"] or _state["done"]


def _handle(signum) -> None:
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    _raise(signum, None)


def _raise(signum, frame):
    if _deferred(signum):
        return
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


def _ctrl_c(signum, frame):
    if not _deferred(signum):
        signal.default_int_handler(signum, frame)


def install() -> None:
    """Raise :class:`Interrupted` on SIGTERM and SIGHUP, KeyboardInterrupt on SIGINT, each until the
    command's outputs are committed (main thread only, as Python requires)."""
    sys.unraisablehook = _quiet_unraisable
    _state.update(held=False, pending=None, done=False)
    _received.clear()   # a command run in-process after another starts uninterrupted
    for sig in SIGNALS:
        signal.signal(sig, _raise)
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _ctrl_c)
