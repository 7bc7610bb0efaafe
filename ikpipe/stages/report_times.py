"""The report's stage wall times, read from a ``dvc repro`` (or ``dvc exp run``) log with a Unix
timestamp on every line::

    dvc repro 2>&1 | while IFS= read -r line; do printf '%s %s\\n' "$(date +%s)" "$line"; done > repro.log

A stage runs from its "Running stage" line to the next one (the last to the log's last line).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import NamedTuple

from .. import REFERENCE
from ..errors import IkpipeError

STAGE_LINE = re.compile(r"Running stage '([^']+)'")

KINDS = ("robot", "sample", "train", "eval", "export", "sim", "report")
"""The study's stage kinds (dvc.yaml), in the order the table lists them; ``eval-dls`` and
``export-dls`` count as ``eval`` and ``export`` with the family ``dls``."""

LOG_ADVICE = ("give the log of a dvc repro with a Unix timestamp on every line "
              "(docs/pipeline.md: stage wall times), or leave the option out")


def stage_seconds(lines) -> list[tuple[str, float]]:
    """(dvc stage name, wall seconds) in the order the log ran them; lines without a leading
    timestamp are skipped."""
    rows, name, start, last = [], None, None, None
    for line in lines:
        stamp, _, text = line.partition(" ")
        try:
            now = float(stamp)
        except ValueError:
            continue
        last = now
        found = STAGE_LINE.search(text)
        if found:
            if name is not None:
                rows.append((name, now - start))
            name, start = found.group(1), now
    if name is not None:
        rows.append((name, last - start))
    return rows


class StageLog(NamedTuple):
    """A read stage log: its path as the report names it, and its :func:`stage_seconds`."""

    source: str
    rows: list[tuple[str, float]]


def read_stage_log(path: Path) -> StageLog:
    """The :class:`StageLog` of the log file ``path``; IkpipeError when it is missing or names no stage."""
    try:
        with open(path, encoding="utf-8", errors="replace") as log:
            rows = stage_seconds(log)
    except OSError as exc:
        raise IkpipeError(f"stage log {path}: {exc.strerror or exc}; {LOG_ADVICE}") from None
    if not rows:
        raise IkpipeError(f"stage log {path} has no timestamped \"Running stage\" line; {LOG_ADVICE}")
    return StageLog(Path(path).as_posix(), rows)


def _split(stage: str) -> tuple[str, str | None, str | None]:
    """``'eval@wam7-mlp'`` → ``('eval', 'wam7', 'mlp')``; ``'eval-dls@wam7'`` → ``('eval', 'wam7', 'dls')``;
    ``'report'`` → ``('report', None, None)``. Robot names may hold ``-``, family names do not."""
    kind, _, key = stage.partition("@")
    family = None
    if kind.endswith(f"-{REFERENCE}"):
        kind, family = kind.removesuffix(f"-{REFERENCE}"), REFERENCE
    elif kind in ("train", "eval", "export", "sim") and "-" in key:
        key, _, family = key.rpartition("-")
    return kind, key or None, family


def stage_table(log: StageLog) -> list[str]:
    """Markdown lines of ``log``: the total, the minutes per stage kind, and a table of seconds with a row
    per stage kind and a column per robot (a cell lists each family's stage)."""
    robots, cells, minutes = [], {}, {}
    for stage, seconds in log.rows:
        kind, robot, family = _split(stage)
        minutes[kind] = minutes.get(kind, 0.0) + seconds / 60
        if robot is not None and robot not in robots:
            robots.append(robot)
        text = f"{family} {seconds:.0f}" if family else f"{seconds:.0f}"
        cells.setdefault((kind, robot), []).append(text)
    robots = robots or ["study"]
    kinds = [k for k in KINDS if k in minutes] + sorted(k for k in minutes if k not in KINDS)
    total = sum(seconds for _, seconds in log.rows) / 60
    lines = [f"From `{log.source}`: **{total:.1f} min** for {len(log.rows)} stages; "
             + ", ".join(f"{kind} {minutes[kind]:.1f}" for kind in kinds) + " min.", "",
             "| stage (s) | " + " | ".join(robots) + " |", "|---|" + "---|" * len(robots)]
    for kind in kinds:
        if (kind, None) in cells:   # a stage of the whole study (the report): its time in the first column
            row = [", ".join(cells[kind, None])] + [""] * (len(robots) - 1)
        else:
            row = [", ".join(cells.get((kind, robot), [])) for robot in robots]
        lines.append(f"| {kind} | " + " | ".join(row) + " |")
    return [*lines, ""]
