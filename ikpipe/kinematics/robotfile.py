"""The robot file's schema: a standard-DH table in YAML, checked field by field (docs/architecture.md,
robot files; the thesis' tables 3-1, 3-3 and 5-1 are written in it). Degrees and the file's length
unit in the file, radians inside."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..errors import IkpipeError
from ..urdf import transform

TASK_ROWS = ("x", "y", "z", "wx", "wy", "wz")
"""Rows of the 6-D geometric Jacobian: linear velocity, then angular velocity (eq. 2.10)."""


@dataclass(frozen=True)
class Joint:
    """One standard-DH link (thesis §2.3, eq. 2.6): A = Rz(θ) · Tz(d) · Tx(a) · Rx(α).

    For a revolute joint θ = q + offset and ``d`` is fixed; for a prismatic joint
    d = q + offset and ``theta`` is fixed. ``lower``/``upper`` bound q (rad or
    length unit); a continuous joint's limits are used for sampling only.
    """

    kind: str
    a: float
    alpha: float
    d: float
    theta: float
    offset: float
    lower: float
    upper: float
    continuous: bool = False

    @property
    def revolute(self) -> bool:
        return self.kind == "revolute"


LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "ft": 0.3048}
"""Length units a robot file may use, with their size in metres (for the magnitude check)."""

MAX_LENGTH_M = 100.0
"""Largest DH length (a, d, a prismatic offset or limit) a robot file may give, in metres."""

MAX_ANGLE_DEG = 720.0
"""Largest DH angle, joint limit or home angle a robot file may give, in degrees."""

NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,63}")
"""A robot name: it names folders, MLflow experiments and artifact paths, so never a path."""

_TOP_KEYS = ("name", "description", "convention", "length_unit", "task", "home_deg", "base", "tool", "joints")
_TRANSFORM_KEYS = ("xyz", "rpy_deg")
_JOINT_KEYS = {"revolute": ("type", "a", "alpha_deg", "d", "offset_deg", "min_deg", "max_deg", "continuous"),
               "prismatic": ("type", "a", "alpha_deg", "theta_deg", "offset", "min", "max", "continuous")}


def number_field(value, where: str, bound: float = math.inf, unit: str = "") -> float:
    """``value`` as a finite float with |value| <= ``bound`` (in ``unit``); IkpipeError naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise IkpipeError(f"{where} must be a finite number, got {value!r}")
    number = float(value) if abs(value) < 1e308 else math.inf   # a huge int would overflow float()
    if not math.isfinite(number):
        raise IkpipeError(f"{where} must be a finite number, got {value!r}")
    if abs(number) > bound:
        raise IkpipeError(f"{where} = {value!r} is implausible (at most {bound:g} {unit} in size); "
                          "check the value and its unit")
    return number


def _unknown_keys(entry: dict, known, where: str) -> None:
    unknown = [k for k in entry if k not in known]
    if unknown:
        raise IkpipeError(f"{where}: unknown field {unknown[0]!r}; the fields are {', '.join(known)}")


def robot_fields(spec, source: str) -> dict:
    """A parsed robot file ``spec`` (named ``source`` in errors) checked field by field, as the keyword
    arguments of :class:`~ikpipe.kinematics.robot.Robot` (angles in radians, lengths in the file's unit)."""
    if not isinstance(spec, dict):
        raise IkpipeError(f"{source}: a robot file is a YAML mapping with name, task and joints")
    for key in ("name", "task", "joints"):
        if key not in spec:
            raise IkpipeError(f"{source}: missing field '{key}'")
    _unknown_keys(spec, _TOP_KEYS, source)
    name = spec["name"]
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise IkpipeError(f"{source}: 'name' must be a name such as planar3r (letters, digits, _ and -, starting "
                          f"with a letter, at most 64 characters), got {name!r}")
    description = spec.get("description", "")
    if not isinstance(description, str):
        raise IkpipeError(f"{source}: 'description' must be text, got a {type(description).__name__}")
    unit = spec.get("length_unit", "m")
    if not isinstance(unit, str) or unit not in LENGTH_UNITS:
        raise IkpipeError(f"{source}: 'length_unit' must be one of {', '.join(LENGTH_UNITS)}, got {unit!r}")
    max_length = MAX_LENGTH_M / LENGTH_UNITS[unit]
    convention = spec.get("convention", "standard-dh")
    if convention != "standard-dh":
        raise IkpipeError(f"{source}: convention {convention!r} is not supported; use 'standard-dh'")
    task = spec["task"]
    if not isinstance(task, list) or not task:
        raise IkpipeError(f"{source}: 'task' must be a non-empty list of rows from {list(TASK_ROWS)}")
    for row in task:
        if not isinstance(row, str) or row not in TASK_ROWS:
            raise IkpipeError(f"{source}: task row {row!r} is not one of {list(TASK_ROWS)}")
    if len(set(task)) != len(task):
        raise IkpipeError(f"{source}: task rows must not repeat, got {task}")
    task = [row for row in TASK_ROWS if row in task]  # canonical order: linear, then angular
    entries = spec["joints"]
    if not isinstance(entries, list) or not entries:
        raise IkpipeError(f"{source}: 'joints' must list at least one joint")
    joints = [_joint_from_entry(entry, f"{source}: joint {i + 1}", unit, max_length)
              for i, entry in enumerate(entries)]
    home = spec.get("home_deg")
    if home is not None:
        if not isinstance(home, list) or len(home) != len(joints):
            raise IkpipeError(f"{source}: 'home_deg' must list {len(joints)} values, one per joint")
        home = [number_field(v, f"{source}: home_deg[{i}]", *((MAX_ANGLE_DEG, "degrees") if j.revolute else
                                                          (max_length, unit)))
                for i, (v, j) in enumerate(zip(home, joints))]
        home = [math.radians(v) if j.revolute else v for v, j in zip(home, joints)]
        for i, (v, j) in enumerate(zip(home, joints)):
            if not j.continuous and not (j.lower <= v <= j.upper):
                raise IkpipeError(f"{source}: home_deg[{i}] lies outside joint {i + 1}'s limits")
    frames = {key: _transform_from_entry(spec[key], f"{source}: {key}", unit, max_length)
              for key in ("base", "tool") if key in spec}
    return {"name": name, "joints": joints, "task": task, "home": home, "length_unit": unit,
            "description": description, **frames}


def _transform_from_entry(entry, where: str, unit: str, max_length: float) -> np.ndarray:
    """A ``base``/``tool`` field, {xyz: [x, y, z], rpy_deg: [roll, pitch, yaw]} (the URDF origin's
    convention: R = Rz(yaw)·Ry(pitch)·Rx(roll)), as a 4×4 transform."""
    if not isinstance(entry, dict):
        raise IkpipeError(f"{where} must be a mapping {{xyz: [x, y, z], rpy_deg: [roll, pitch, yaw]}}")
    _unknown_keys(entry, _TRANSFORM_KEYS, where)
    values = []
    for key, bound in (("xyz", (max_length, unit)), ("rpy_deg", (MAX_ANGLE_DEG, "degrees"))):
        vector = entry.get(key, [0, 0, 0])
        if not isinstance(vector, list) or len(vector) != 3:
            raise IkpipeError(f"{where}: '{key}' must list 3 numbers, got {vector!r}")
        values.append([number_field(v, f"{where}: {key}[{i}]", *bound) for i, v in enumerate(vector)])
    return transform(values[0], [math.radians(v) for v in values[1]])


def _joint_from_entry(entry, where: str, unit: str, max_length: float) -> Joint:
    if not isinstance(entry, dict):
        raise IkpipeError(f"{where}: each joint is a mapping such as {{type: revolute, a: 1, alpha_deg: 0, ...}}")
    kind = entry.get("type", "revolute")
    if not isinstance(kind, str) or kind not in _JOINT_KEYS:
        raise IkpipeError(f"{where}: unknown joint type {kind!r}; use 'revolute' or 'prismatic'")
    _unknown_keys(entry, _JOINT_KEYS[kind], where)
    continuous = entry.get("continuous", False)
    if not isinstance(continuous, bool):
        raise IkpipeError(f"{where}: 'continuous' must be true or false (unquoted), got {continuous!r}")

    def field(key: str, default=None) -> float:
        if key not in entry:
            if default is None:
                raise IkpipeError(f"{where}: missing field '{key}'")
            return default
        bound = (MAX_ANGLE_DEG, "degrees") if key.endswith("_deg") else (max_length, unit)
        return number_field(entry[key], f"{where}: '{key}'", *bound)

    a = field("a")
    alpha = math.radians(field("alpha_deg"))
    if kind == "revolute":
        d = field("d")
        offset = math.radians(field("offset_deg", 0.0))
        theta = 0.0
        default_limit = 180.0 if continuous else None
        lower = math.radians(field("min_deg", None if default_limit is None else -default_limit))
        upper = math.radians(field("max_deg", default_limit))
    else:
        theta = math.radians(field("theta_deg"))
        offset = field("offset", 0.0)
        d = 0.0
        if continuous:
            raise IkpipeError(f"{where}: a prismatic joint cannot be continuous")
        lower, upper = field("min"), field("max")
    if not lower < upper:
        raise IkpipeError(f"{where}: the minimum must be below the maximum")
    return Joint(kind, a, alpha, d, theta, offset, lower, upper, continuous)
