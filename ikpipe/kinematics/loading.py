"""Robots by name or file: the bundled robot files, a user's YAML robot file, or a URDF's serial chain
(converted by :mod:`ikpipe.urdf`)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import IkpipeError
from ..urdf import is_urdf_path, urdf_to_robot_yaml
from ..yamlio import read_yaml_text
from .robot import Robot
from .robotfile import LENGTH_UNITS, TASK_ROWS

def bundled_robots() -> list[str]:
    """Names of the robot files shipped in ``ikpipe/robots``."""
    folder = resources.files("ikpipe") / "robots"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def load_robot(name_or_path: str | Path, *, base: str | None = None, tip: str | None = None, task=None,
               length_unit: str = "m", name: str | None = None) -> Robot:
    """Load a bundled robot by name (``planar3r``, ``titan2``, ``wam7``), a user's YAML file by path, or
    the serial chain of a URDF file (``.urdf``) from link ``base`` (default: the root link) to link
    ``tip`` (default: the only leaf link), with the task rows ``task`` (default all six) in
    ``length_unit`` (the URDF's metres converted; see :mod:`ikpipe.urdf`), named ``name`` (default
    the URDF's robot name)."""
    text = str(name_or_path)
    path = Path(text)
    if is_urdf_path(path):
        if task is not None and (not isinstance(task, (list, tuple)) or not task):
            raise IkpipeError(f"task must be a non-empty list of rows from {list(TASK_ROWS)}, got {task!r}")
        for row in task or ():
            if row not in TASK_ROWS:
                raise IkpipeError(f"task row {row!r} is not one of {list(TASK_ROWS)}")
        if length_unit not in LENGTH_UNITS:
            raise IkpipeError(f"length_unit must be one of {', '.join(LENGTH_UNITS)}, got {length_unit!r}")
        robot = Robot.from_yaml_text(urdf_to_robot_yaml(path, base=base, tip=tip, task=task, length_unit=length_unit,
                                                        unit_m=LENGTH_UNITS[length_unit], name=name), f"URDF {path}")
        robot.source_path = path
        return robot
    if (base, tip, task, length_unit, name) != (None, None, None, "m", None):
        raise IkpipeError(f"robot {text!r}: base, tip, task, length_unit and name options apply to URDF files (.urdf) "
                          "only; a YAML robot file gives its task and unit itself")
    if path.suffix in (".yaml", ".yml") or path.exists() or "/" in text:
        missing = f"give a bundled name ({', '.join(bundled_robots())}) or a path to a YAML robot file"
        robot = Robot.from_yaml_text(read_yaml_text(path, "robot file", missing=missing), str(path))
        robot.source_path = path
        return robot
    known = bundled_robots()
    if text not in known:
        raise IkpipeError(f"unknown robot {text!r}; known robots: {', '.join(known)} "
                          "(or give a path to your own robot YAML file)")
    source = (resources.files("ikpipe") / "robots" / f"{text}.yaml").read_text(encoding="utf-8")
    return Robot.from_yaml_text(source, f"{text}.yaml")
