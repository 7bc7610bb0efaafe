"""The master → slave map of the WAM → Titan II teleoperation loop (thesis §3.3).

The master's end-effector motion since its home is seen in the slave's base frame: a position offset
c·s·R·(p_m(q) − p_m(home)) (c the master → slave length-unit factor, s the motion scale, R the fixed
master-to-slave base rotation) and a rotation R·(R_m(q)·R_m(home)ᵀ)·Rᵀ. Two users: the teleop test
path (:mod:`ikpipe.evaluation.trajectories`, a smooth motion inside the master's joint box) and a
working region declared from the master's workspace (:mod:`ikpipe.region`, the box itself).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import IkpipeError
from .kinematics import Robot

LENGTH_TO_METRES = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "inch": 0.0254, "in": 0.0254}
"""Length units a robot file may use, in metres (teleop converts the WAM's metres)."""

WORKSPACE_GRID_POINTS = 5
"""Grid points per master joint over its box when bounding the workspace (5⁷ = 78,125 WAM
configurations): the bounds are the grid's maxima; the WAM box's lie on its corners (9 points per
joint give the same values), and a region adds its margin beyond them."""


def unit_factor(master: Robot, slave: Robot) -> float:
    """Master length unit → slave length unit (e.g. m → inch = 39.37)."""
    try:
        return LENGTH_TO_METRES[master.length_unit] / LENGTH_TO_METRES[slave.length_unit]
    except KeyError as exc:
        raise IkpipeError(f"unknown length unit {exc.args[0]!r}; use one of {', '.join(LENGTH_TO_METRES)}") from exc


def master_motion(master: Robot, amplitude: np.ndarray, harmonics: np.ndarray, t: np.ndarray,
                  duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Teleop master joint path q = home + a ⊙ (1 − cos(2π n t / T))/2 from its home, inside the box
    home + [0, a]: q ``(K, dof)`` and q̇ ``(K, dof)`` (rad, rad/s); amplitude ``a`` in radians,
    harmonics ``n`` integer cycles per ``duration``."""
    w = 2 * math.pi * np.asarray(harmonics, dtype=np.float64) / duration
    q = master.home + amplitude * 0.5 * (1 - np.cos(np.outer(t, w)))
    qdot = amplitude * 0.5 * w * np.sin(np.outer(t, w))
    return q, qdot


def in_slave_frame(master: Robot, q_master: np.ndarray, scale: float,
                   rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The master's motion since its home for configurations ``q_master (N, dof)``, seen in the slave
    base: position offsets ``(N, 3)`` (slave length unit; ``scale`` = unit factor × motion scale) and
    rotations ``(N, 3, 3)`` (``rotation`` ``(3, 3)`` the master-to-slave base rotation)."""
    home = master.fk(master.home[None, :])[0]
    pose = master.fk(q_master)
    offset = scale * (pose[:, :3, 3] - home[:3, 3]) @ rotation.T
    relative = pose[:, :3, :3] @ home[:3, :3].T
    return offset, rotation @ relative @ rotation.T


def workspace_bounds(master: Robot, amplitude: np.ndarray, scale: float,
                     rotation: np.ndarray) -> tuple[float, float]:
    """The largest TCP offset (slave unit) and rotation angle (rad) the master's joint box
    home + [0, amplitude] (rad) commands, over a grid of :data:`WORKSPACE_GRID_POINTS` per joint."""
    from scipy.spatial.transform import Rotation   # lazily: its import costs 0.4 s
    axes = [np.linspace(0.0, a, WORKSPACE_GRID_POINTS if a else 1) for a in amplitude]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, master.dof)
    offset, turned = in_slave_frame(master, master.home + grid, scale, rotation)
    angle = np.linalg.norm(Rotation.from_matrix(turned).as_rotvec(), axis=1)
    return float(np.linalg.norm(offset, axis=1).max()), float(angle.max())
