"""``ikpipe ui``: MLflow's web UI over the study's store, and each robot's runs table ranked best first.

With an SQLite store (the default, ``./mlflow.db``) it starts ``mlflow server`` over the database and
its artifacts and stops it, its whole process group, however the command ends (Ctrl-C, SIGTERM, an
error); with ``MLFLOW_TRACKING_URI`` naming a tracking server it only prints that server's links."""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
import time
import urllib.request
from collections.abc import Callable

from .. import mlflow_runs
from ..errors import IkpipeError
from ..interrupts import raise_if_interrupted
from ..mlflow_runs.store import sqlite_path
from . import to_stderr

START_TIMEOUT_S = 120
"""How long ``mlflow server`` may take to answer its health check."""

STOP_TIMEOUT_S = 10
"""How long the server gets to stop after SIGTERM before it is killed."""


def check_port(port: int) -> None:
    """IkpipeError unless ``port`` can name a TCP port a user may listen on."""
    if not 1 <= port <= 65535:
        raise IkpipeError(f"--port must be a TCP port from 1 to 65535, got {port}")


def check_app_installed() -> None:
    """IkpipeError unless ``mlflow server`` can find ikpipe's app (the ``mlflow.app`` entry point
    ``ikpipe`` that ``pip install`` registers): a checkout updated over an older editable install
    lacks it until it is reinstalled."""
    from importlib.metadata import entry_points

    if not entry_points(group="mlflow.app", name="ikpipe"):
        raise IkpipeError("mlflow server cannot find ikpipe's UI app: this ikpipe install predates it; reinstall "
                          "it (pip install -e . in the checkout, or pip install ikpipe) and run ikpipe ui again")


def run(host: str, port: int, *, on_ready: Callable[[str, dict[str, str]], None],
        progress: Callable[[str], None] = to_stderr) -> None:
    """Serve the store's UI on ``host:port`` until the command is stopped; ``on_ready(experiment list
    URL, {robot: runs table URL})`` once it answers. IkpipeError (before anything starts) when the
    store has no evaluated robot or the port is bad, or when the server does not start (its last
    lines said)."""
    check_port(port)
    uri = mlflow_runs.check_store()
    database = sqlite_path(uri)
    if database is None:   # a tracking server: its own UI
        on_ready(mlflow_runs.experiments_link(uri.rstrip("/")), mlflow_runs.runs_table_links(uri.rstrip("/"), uri))
        return
    if not database.is_file():
        raise IkpipeError(f"no MLflow store at {database}: run the study first (`dvc repro`, or `ikpipe train` and "
                          "`ikpipe eval`), or set MLFLOW_TRACKING_URI to the store to show")
    check_app_installed()
    base = f"http://{host}:{port}"
    links = mlflow_runs.runs_table_links(base, uri)
    if not links:
        raise IkpipeError(f"the MLflow store {database} holds no evaluated robot: run `ikpipe eval` (or `dvc repro`) "
                          "first")
    with tempfile.TemporaryFile() as log:
        server = subprocess.Popen(mlflow_runs.server_command(uri, host, port), stdout=log, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL, start_new_session=True)   # Ctrl-C reaches us, not it
        try:
            _wait_until_up(server, base, log)
            progress(f"MLflow UI at {base} (the store {database}); Ctrl-C stops it")
            on_ready(mlflow_runs.experiments_link(base), links)
            while server.poll() is None:
                raise_if_interrupted()
                time.sleep(0.2)
            raise IkpipeError(f"mlflow server stopped by itself (exit {server.returncode}): {_tail(log)}")
        finally:
            stop_server(server)


def _wait_until_up(server: subprocess.Popen, base: str, log) -> None:
    """Return once ``server`` answers ``base/health``; IkpipeError when it exits first or takes too long."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        if server.poll() is not None:
            raise IkpipeError(f"mlflow server did not start (exit {server.returncode}): {_tail(log)}; is the port "
                              "taken? give another --port")
        try:
            with urllib.request.urlopen(f"{base}/health", timeout=2) as answer:
                if answer.status == 200:
                    return
        except OSError:
            pass
        if time.monotonic() > deadline:
            raise IkpipeError(f"mlflow server did not answer {base}/health within {START_TIMEOUT_S} s: {_tail(log)}")
        raise_if_interrupted()
        time.sleep(0.3)


def _tail(log, lines: int = 3) -> str:
    """The last ``lines`` non-empty lines the server wrote, joined."""
    log.flush()
    log.seek(0)
    text = log.read().decode("utf-8", "replace")
    return " | ".join([line.strip() for line in text.splitlines() if line.strip()][-lines:]) or "no output"


def stop_server(server: subprocess.Popen) -> None:
    """Stop the process group of ``server`` (a process started in a new session): SIGTERM, then SIGKILL
    after :data:`STOP_TIMEOUT_S`; returns once it has exited or both have been sent."""
    for sig, wait in ((signal.SIGTERM, STOP_TIMEOUT_S), (signal.SIGKILL, STOP_TIMEOUT_S)):
        try:
            os.killpg(server.pid, sig)
        except ProcessLookupError:
            break
        try:
            server.wait(wait)
            break
        except subprocess.TimeoutExpired:
            continue


__all__ = ["check_port", "run", "stop_server"]
