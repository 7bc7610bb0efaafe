"""Cartesian test trajectories of thesis chapter 6 and the WAM → Titan II teleoperation loop (§3.3).

A :class:`Trajectory` samples a desired end-effector motion at times
t_k = k·Δt, k = 0…K−1: positions x_d and velocities ẋ_d in the robot's task rows
(linear rows in the robot file's length unit, angular rows in rad/s), and, for a
task with angular rows, the desired orientation R_d. Every trajectory starts at
the end-effector pose of its start configuration q0 (the robot's home unless the
parameters say otherwise) and is closed (ends where it starts) unless it is a
teleoperation recording.

Every trajectory is defined in params.yaml's ``eval.trajectories.<robot>.<name>`` (which paths a
robot gets and all their numbers; nothing is defaulted here but the start configuration). A
definition names its ``kind`` (default: its name), ``dt`` and ``duration`` (s, > 0), optionally
``q0_deg`` (the start configuration, degrees for revolute joints; default the robot's home), and
exactly the keys of its kind (:data:`KIND_KEYS`):

- ``circle`` (``radius``, ``center_angle_deg``, ``yaw_deg``, ``tilt_deg``): one turn at constant
  speed (thesis Figure 6-1: planar3r, home 18°/70°/70°, r = 0.3 m, 10 s, Δt = 0.01 s).
- ``rectangle`` (``width``, ``height``, ``yaw_deg``, ``tilt_deg``): w × h at constant speed
  starting at a corner, in a plane that may be tilted (Table 6-4's "Rectangular").
- ``path3d`` (``amplitude``: x, y, z): a figure-eight with a vertical component, position
  commanded and orientation held (ω_d = 0), the Titan II's 3-D test path (§6.4.3; 200 Hz, §3.2).
- ``teleop`` (``master``, ``amplitude_deg``, ``harmonics``, ``motion_scale``,
  ``base_rotation_deg``): a smooth master joint motion q_w(t) from the master's home, mapped
  through its FK and Jacobian to an end-effector twist, then to the slave's base frame (m → in,
  motion scale, fixed base rotation): the HLC loop of §3.3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import IkpipeError
from ..kinematics import NAME_PATTERN, Robot, load_robot
from ..resources import check_memory
from ..settings import EvalSettings
from ..teleop import in_slave_frame, master_motion, unit_factor

@dataclass(frozen=True)
class Trajectory:
    """A sampled desired end-effector motion.

    t ``(K,)`` s; x_d ``(K, task)``: linear rows are positions, angular rows the
    rotation vector of R_d·R_d[0]ᵀ (rad, base frame; display only — orientation
    errors use R_d); xdot_d ``(K, task)`` linear (unit/s) and angular (rad/s)
    velocity; R_d ``(K, 3, 3)`` desired orientation or None when the task has no
    angular rows; q0 ``(dof,)`` start configuration; dt s.
    """

    name: str
    kind: str
    t: np.ndarray
    x_d: np.ndarray
    xdot_d: np.ndarray
    dt: float
    q0: np.ndarray
    R_d: np.ndarray | None = None

    @property
    def steps(self) -> int:
        return len(self.t)


TRACK_BYTES_PER_STEP = 800
"""Memory a track holds per step: ~100 float64 (q, J†, command, error curves)."""


def trajectory_specs(robot: Robot, settings: EvalSettings, source: str = "params.yaml") -> dict[str, dict]:
    """The trajectories the eval settings (:func:`ikpipe.params.eval_settings`) define for ``robot``:
    name → definition, in file order; errors name ``source``, the params file they came from.

    A trajectory set to null (``rectangle: null``) is dropped, so that a preset or an override
    (``dvc exp run -S eval.trajectories.titan2.teleop=null``) can run a subset.
    """
    per_robot = settings.trajectories.get(robot.name) or {}
    if not isinstance(per_robot, dict):
        raise IkpipeError(f"{source}: eval.trajectories.{robot.name} must map trajectory names to "
                          f"definitions")
    specs = {name: spec for name, spec in per_robot.items() if spec is not None}
    for name in specs:
        # names become file names (curves/<name>_<mode>.csv, plots) and metric keys
        if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
            raise IkpipeError(f"{source}: eval.trajectories.{robot.name}: trajectory name {name!r} must be an "
                              "identifier (a letter, then letters, digits, _ or -; at most 64)")
    if not specs:
        raise IkpipeError(f"{source}: eval.trajectories has no trajectory for robot {robot.name!r}; "
                          f"add one (e.g. circle: {{radius: ..., center_angle_deg: 0, yaw_deg: 0, tilt_deg: 0, "
                          f"duration: ..., dt: ...}})")
    return specs


def build(robot: Robot, name: str, spec: dict, source: str = "params.yaml") -> Trajectory:
    """Build trajectory ``name`` for ``robot`` from its definition (see the module docstring);
    IkpipeError naming ``source`` and the key of ``eval.trajectories.<robot>.<name>`` that is wrong."""
    where = f"{source}: eval.trajectories.{robot.name}.{name}"
    kind = _check_keys(spec, where, name)
    dt = _positive(spec, "dt", where)
    duration = _positive(spec, "duration", where)
    steps = int(round(duration / dt))
    check_memory(TRACK_BYTES_PER_STEP * steps, f"trajectory {name} ({steps:,} steps)", "shorten its duration or raise dt")
    if steps < 2:
        raise IkpipeError(f"{where}: duration {duration} s holds fewer than 2 steps of dt = {dt} s")
    t = np.arange(steps + 1) * dt
    q0 = _start(robot, spec, where)
    pose0 = robot.fk(q0)[0]
    pos, vel, rot, omega = BUILDERS[kind](robot, spec, where, t, duration, pose0)
    traj = _assemble(robot, name, kind, t, dt, q0, pos, vel, rot, omega)
    check_reach(robot, traj)
    return traj


def build_all(robot: Robot, settings: EvalSettings, source: str = "params.yaml") -> list[Trajectory]:
    """Every trajectory the eval settings define for ``robot`` (see :func:`build`)."""
    return [build(robot, name, spec, source) for name, spec in trajectory_specs(robot, settings, source).items()]


def _check_keys(spec, where: str, name: str) -> str:
    """The kind of definition ``spec``; IkpipeError on an unknown kind or a missing or extra key."""
    if not isinstance(spec, dict):
        raise IkpipeError(f"{where} must be a mapping (kind, dt, duration and the kind's keys), got {spec!r}")
    kind = spec.get("kind", name)
    if kind not in KIND_KEYS:
        raise IkpipeError(f"{where}: unknown trajectory kind {kind!r}; known kinds: {', '.join(sorted(KIND_KEYS))}")
    required = {"dt", "duration", *KIND_KEYS[kind]}
    missing = [key for key in sorted(required) if key not in spec]
    if missing:
        raise IkpipeError(f"{where}: missing parameter '{missing[0]}' (a {kind} needs "
                          f"{', '.join(sorted(required))})")
    extra = [key for key in spec if key not in required | OPTIONAL_KEYS]
    if extra:
        raise IkpipeError(f"{where}: unknown parameter '{extra[0]}' for a {kind} (it takes "
                          f"{', '.join(sorted(required | OPTIONAL_KEYS))})")
    return kind


# -- builders: each returns position (K,3), velocity (K,3), orientation (K,3,3), ω (K,3) ----------

def _circle(robot, spec, where, t, duration, pose0):
    """Constant-speed circle, one turn in ``duration``; the centre lies ``radius`` from the start
    in direction ``center_angle_deg`` within the plane (yaw_deg, tilt_deg)."""
    radius = _positive(spec, "radius", where)
    u, v = _plane(spec, where)
    phi0 = math.radians(_number(spec, "center_angle_deg", where))
    to_center = math.cos(phi0) * u + math.sin(phi0) * v
    center = pose0[:3, 3] + radius * to_center
    omega = 2 * math.pi / duration
    # Angle of the start seen from the centre, then counter-clockwise in the (u, v) plane.
    ang = phi0 + math.pi + omega * t
    pos = center + radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v)
    vel = radius * omega * (-np.sin(ang)[:, None] * u + np.cos(ang)[:, None] * v)
    return pos, vel, *_held(pose0, len(t))


def _rectangle(robot, spec, where, t, duration, pose0):
    """w × h rectangle at constant speed from the start corner: +u, +v, −u, −v."""
    width, height = _positive(spec, "width", where), _positive(spec, "height", where)
    u, v = _plane(spec, where)
    edges = [(width, u), (height, v), (width, -u), (height, -v)]
    speed = 2 * (width + height) / duration
    s = speed * t                                   # arc length travelled
    pos = np.repeat(pose0[None, :3, 3], len(t), axis=0)
    vel = np.zeros((len(t), 3))
    start = 0.0
    for length, direction in edges:
        along = np.clip(s - start, 0.0, length)
        pos += along[:, None] * direction
        on_edge = (s >= start) & (s < start + length)
        vel[on_edge] = speed * direction
        start += length
    return pos, vel, *_held(pose0, len(t))


def _path3d(robot, spec, where, t, duration, pose0):
    """Figure-eight with a vertical component (§6.4.3's Titan path), closed and smooth:
    offset = (a_x sin φ, a_y sin 2φ, a_z (1 − cos φ)/2) with φ = 2π·s(t/T) and the quintic
    s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, so the path starts and ends at rest."""
    amp = _vector3(spec, "amplitude", where)
    tau = t / duration
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    sdot = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration
    phi, phidot = 2 * math.pi * s, 2 * math.pi * sdot
    offset = np.stack([amp[0] * np.sin(phi), amp[1] * np.sin(2 * phi), amp[2] * np.sin(phi / 2) ** 2], axis=1)
    rate = np.stack([amp[0] * np.cos(phi), 2 * amp[1] * np.cos(2 * phi),
                     amp[2] * 0.5 * np.sin(phi)], axis=1) * phidot[:, None]
    return pose0[:3, 3] + offset, rate, *_held(pose0, len(t))


def _teleop(robot, spec, where, t, duration, pose0):
    """WAM master motion q_w(t) = q_w,home + a ⊙ (1 − cos(2π n t / T))/2 (smooth, closed), through WAM FK
    and Jacobian (§3.3) to the twist (v_w, ω_w), mapped to the slave (:mod:`ikpipe.teleop`): v = c·s·R v_w,
    ω = R ω_w with c the m → slave-unit factor, s the motion scale and R the master-to-slave base rotation."""
    master = load_robot(spec["master"])
    if tuple(master.task) != ("x", "y", "z", "wx", "wy", "wz"):
        raise IkpipeError(f"{where}.master: teleop master {master.name} must have the 6-D task x..wz")
    amp = _per_joint(spec, "amplitude_deg", master, where)
    harm = _per_joint(spec, "harmonics", master, where)
    qm, qm_dot = master_motion(master, amp, harm, t, duration)
    scale = _positive(spec, "motion_scale", where) * unit_factor(master, robot)
    rot = Rotation.from_euler("xyz", _vector3(spec, "base_rotation_deg", where), degrees=True).as_matrix()
    twist = np.einsum("kij,kj->ki", master.jacobian(qm, full=True), qm_dot)
    offset, turned = in_slave_frame(master, qm, scale, rot)
    # R_d = R · (R_w R_w0ᵀ) · Rᵀ · R_0: the master's rotation since the start, seen in the slave base.
    return pose0[:3, 3] + offset, scale * twist[:, :3] @ rot.T, turned @ pose0[:3, :3], twist[:, 3:] @ rot.T


BUILDERS = {"circle": _circle, "rectangle": _rectangle, "path3d": _path3d, "teleop": _teleop}
"""The generator of each kind: (robot, definition, where, t, duration, start pose) → position (K, 3),
velocity (K, 3), orientation (K, 3, 3), ω (K, 3)."""

KIND_KEYS = {
    "circle": ("radius", "center_angle_deg", "yaw_deg", "tilt_deg"),
    "rectangle": ("width", "height", "yaw_deg", "tilt_deg"),
    "path3d": ("amplitude",),
    "teleop": ("master", "amplitude_deg", "harmonics", "motion_scale", "base_rotation_deg"),
}
"""The keys each kind's definition must give, besides ``dt`` and ``duration``."""

OPTIONAL_KEYS = frozenset({"kind", "q0_deg"})
"""Keys any definition may give: ``kind`` (default: the trajectory's name) and ``q0_deg`` (default: the home)."""


# -- helpers ------------------------------------------------------------------------------------

def _assemble(robot, name, kind, t, dt, q0, pos, vel, rot, omega) -> Trajectory:
    """Restrict 3-D motion to the robot's task rows; refuse motion the task cannot command."""
    lin = [i for i in robot.task_index if i < 3]
    ang = [i - 3 for i in robot.task_index if i >= 3]
    free_lin = [i for i in range(3) if i not in lin]
    if free_lin and np.max(np.abs(vel[:, free_lin])) > 1e-12:
        axis = "xyz"[free_lin[int(np.argmax(np.max(np.abs(vel[:, free_lin]), axis=0)))]]
        raise IkpipeError(f"trajectory {name} moves along {axis}, which is not a task row of {robot.name} "
                          f"(task {list(robot.task)}); keep it in the task's plane (tilt_deg/yaw_deg = 0)")
    free_ang = [i for i in range(3) if i not in ang]
    if free_ang and ang and np.max(np.abs(omega[:, free_ang])) > 1e-12:
        raise IkpipeError(f"trajectory {name} rotates about axes outside {robot.name}'s task rows")
    rotvec = Rotation.from_matrix(rot @ rot[0].T).as_rotvec()
    x_d = np.concatenate([pos[:, lin], rotvec[:, ang]], axis=1)
    xdot_d = np.concatenate([vel[:, lin], omega[:, ang]], axis=1)
    return Trajectory(name, kind, t, x_d, xdot_d, float(dt), q0, rot if ang else None)


def reach(robot: Robot) -> float:
    """Upper bound on the end-effector's distance from the base origin: Σ √(a² + d_max²) over links
    (a along the new x axis and d along the previous z axis are orthogonal)."""
    total = 0.0
    for j in robot.joints:
        d = j.d if j.revolute else max(abs(j.lower + j.offset), abs(j.upper + j.offset))
        total += math.hypot(j.a, d)
    return total


def check_reach(robot: Robot, traj: Trajectory) -> None:
    """IkpipeError naming the first sample (time, point) that lies beyond the robot's reach."""
    lin = [i for i in robot.task_index if i < 3]
    if not lin:
        return
    dist = np.linalg.norm(traj.x_d[:, : len(lin)], axis=1)
    limit = reach(robot)
    outside = np.flatnonzero(dist > limit * (1 + 1e-12))
    if outside.size:
        k = int(outside[0])
        point = ", ".join(f"{v:.4g}" for v in traj.x_d[k, : len(lin)])
        raise IkpipeError(f"trajectory {traj.name} leaves the workspace of {robot.name} at t = {traj.t[k]:.3f} s: "
                          f"point ({point}) {robot.length_unit} is {dist[k]:.4g} from the base, reach is "
                          f"{limit:.4g}; make it smaller or move its start")


def _held(pose0, k):
    return np.repeat(pose0[None, :3, :3], k, axis=0), np.zeros((k, 3))


def _plane(spec, where) -> tuple[np.ndarray, np.ndarray]:
    """In-plane unit axes u = Rz(yaw)·x̂, v = Rz(yaw)·Rx(tilt)·ŷ (tilt 0: horizontal plane)."""
    frame = Rotation.from_euler("zx", [_number(spec, "yaw_deg", where), _number(spec, "tilt_deg", where)],
                                degrees=True).as_matrix()
    return frame[:, 0], frame[:, 1]


def _number(spec, key, where) -> float:
    value = spec[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise IkpipeError(f"{where}: '{key}' must be a finite number, got {value!r}")
    return float(value)


def _positive(spec, key, where) -> float:
    value = _number(spec, key, where)
    if value <= 0:
        raise IkpipeError(f"{where}: '{key}' must be a number > 0, got {spec[key]!r}")
    return value


def _vector3(spec, key, where) -> np.ndarray:
    vals = spec[key]
    if not isinstance(vals, list) or len(vals) != 3 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in vals):
        raise IkpipeError(f"{where}: '{key}' must list three numbers (x, y, z), got {vals!r}")
    return np.asarray(vals, dtype=np.float64)


def _per_joint(spec, key, robot, where) -> np.ndarray:
    vals = spec[key]
    if not isinstance(vals, list) or len(vals) != robot.dof:
        raise IkpipeError(f"{where}: '{key}' must list {robot.dof} values, one per {robot.name} joint")
    arr = np.asarray(vals, dtype=np.float64)
    return np.radians(arr) if key.endswith("_deg") else arr


def _start(robot: Robot, spec, where) -> np.ndarray:
    if "q0_deg" not in spec:
        return robot.home.copy()
    vals = spec["q0_deg"]
    if not isinstance(vals, list) or len(vals) != robot.dof:
        raise IkpipeError(f"{where}: 'q0_deg' must list {robot.dof} values")
    return np.array([math.radians(v) if j.revolute else float(v) for v, j in zip(vals, robot.joints)])
