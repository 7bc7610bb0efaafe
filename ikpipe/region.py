"""Working regions: the part of a robot's configuration space a dataset is drawn from and a
learned J† is trusted in.

The thesis samples the whole joint box (§5.2.1, §6.4.2); a teleoperated arm works in a
small part of it, and the box holds singularities whose DLS labels (up to ±1/(2λ)) rule
every squared-error fit. A :class:`Region` is the conjunction of

- a **joint box**: per-joint sub-ranges inside the limits; it also picks a solution
  branch (elbow up/down, wrist flip) by the sign of a joint;
- a **task region** around the end-effector pose of a reference configuration (default:
  the robot's home, the §6.4.3 start pose for the Titan II): the TCP within a ball
  (``radius``) or a box (``box``, offsets per base axis) of the reference TCP, and the tool
  axis (z of the last frame) within a cone of ``cone_deg`` around the reference's;
- a **conditioning rule**: configurations whose smallest singular value σ_min(J) lies
  below ``min_sigma`` are dropped from the dataset.

A teleoperated arm's task region can be declared by its master (thesis §3.3): ``master_workspace``
names the master robot, its joint box home + [0, ``amplitude_deg``] and the map to this robot
(``motion_scale``, ``base_rotation_deg``, as the teleop path declares them; :mod:`ikpipe.teleop`).
The ball's radius is then the larger of ``radius`` and the largest TCP offset that box commands,
and the cone the larger of ``cone_deg`` and its largest rotation; ``margin`` (length) and
``margin_deg`` grow the ball and the cone, so the workspace's edge is not the data's edge.

A region's ``method`` says how its configurations are generated (:mod:`ikpipe.dataset`):

- ``task`` (the default): reached from the reference by continuation towards targets drawn in the
  task region, so they lie on the reference's solution branch, with a redundant task's self-motion
  bounded by ``self_motion_deg`` and a joint jitter of ``jitter_deg`` (:mod:`ikpipe.taskspace`);
  no joint box is needed to pick a branch, and ±360° or continuous joints work;
- ``rejection``: uniform in the joint box, kept where they satisfy the task region and the
  conditioning rule; every IK branch the box holds is in the data, so the box picks the branch.

:meth:`Region.status` is the extrapolation guard of a model trained on a region: 0 inside,
bit :data:`OUTSIDE_JOINT_BOX` and bit :data:`OUTSIDE_TASK_REGION` otherwise (the same codes
the exported C returns). The conditioning rule is not part of the guard: it needs an SVD a
real-time controller does not want, and the task region is what keeps a region away from
its singularities.

Spec (params.yaml ``sample.<robot>.region``; degrees and the robot file's length unit)::

    method: task                  # or rejection
    joints_deg: [null, [-41.4, 78.8], [-180, 0], null, null, null]   # null: the joint's limits
    reference_deg: [0, 60, -110, 30, 0, 0]                            # default: home_deg
    radius: 10.0                  # or box: [[-5, 5], [-5, 5], [-2, 2]]
    cone_deg: 20.0
    master_workspace: {robot: wam7, amplitude_deg: [10, 8, 10, 12, 8, 8, 10], motion_scale: 1.0,
                       base_rotation_deg: [0, 0, 0]}
    margin: 2.0                   # added to the radius (robot unit)
    margin_deg: 5.0               # added to the cone
    min_sigma: 0.1
    self_motion_deg: 10.0         # method task only; redundant tasks
    jitter_deg: 1.0               # method task only
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import IkpipeError
from .kinematics import Robot, load_robot, number_field
from .taskspace import redundancy
from .teleop import unit_factor, workspace_bounds

OUTSIDE_JOINT_BOX = 1
"""Status bit: a joint value lies outside the region's joint box."""

OUTSIDE_TASK_REGION = 2
"""Status bit: the TCP lies outside the position region or the tool axis outside the cone."""

SPEC_KEYS = ("method", "joints_deg", "reference_deg", "radius", "box", "cone_deg", "master_workspace", "margin",
             "margin_deg", "min_sigma", "self_motion_deg", "jitter_deg")

MASTER_WORKSPACE_KEYS = ("robot", "amplitude_deg", "motion_scale", "base_rotation_deg")
"""The keys of a region's ``master_workspace``: the teleop master's joint box home + [0, amplitude_deg]
and its map to the slave, as a teleop path declares them (:mod:`ikpipe.teleop`)."""

METHODS = ("task", "rejection")
"""How a region's configurations are generated: ``task``, reached from the reference on its branch
(:mod:`ikpipe.taskspace`); ``rejection``, uniform in the joint box and kept inside the region."""

DEFAULT_SELF_MOTION_DEG = 10.0
"""A task region's self-motion bound for a redundant task when the spec gives none (deg of joint-space
length around the minimum-norm motion from the reference)."""

DEFAULT_JITTER_DEG = 1.0
"""A task region's joint jitter when the spec gives none (deg, revolute joints)."""


@dataclass(frozen=True)
class Region:
    """A working region of one robot (module docstring), in radians and the robot's length unit.

    joint_lower, joint_upper ``(dof,)``: the joint box; reference_q ``(dof,)``: the configuration
    whose TCP position and tool axis centre the task region; radius or box ``(3, 2)`` (offsets
    from the reference TCP along the base axes, lower and upper) or neither; cone (rad) or None;
    min_sigma or None. ``method`` (:data:`METHODS`) says how configurations are generated;
    ``self_motion`` and ``jitter`` (rad) bound a ``task`` region's self-motion and joint jitter
    (:mod:`ikpipe.taskspace`).
    """

    joint_lower: np.ndarray
    joint_upper: np.ndarray
    reference_q: np.ndarray
    radius: float | None = None
    box: np.ndarray | None = None
    cone: float | None = None
    min_sigma: float | None = None
    method: str = "rejection"
    self_motion: float = 0.0
    jitter: float = 0.0

    @property
    def has_task_region(self) -> bool:
        return self.radius is not None or self.box is not None or self.cone is not None

    def reference_pose(self, robot: Robot) -> np.ndarray:
        """End-effector pose ``(4, 4)`` of the reference configuration."""
        return robot.fk(self.reference_q)[0]

    def task_inside(self, robot: Robot, pose: np.ndarray) -> np.ndarray:
        """Whether poses ``(N, 4, 4)`` satisfy the task region: bool ``(N,)``."""
        ref = self.reference_pose(robot)
        offset = pose[:, :3, 3] - ref[:3, 3]
        inside = np.ones(len(pose), dtype=bool)
        if self.radius is not None:
            inside &= np.einsum("ni,ni->n", offset, offset) <= self.radius ** 2
        if self.box is not None:
            inside &= np.all((offset >= self.box[:, 0]) & (offset <= self.box[:, 1]), axis=1)
        if self.cone is not None:
            inside &= pose[:, :3, 2] @ ref[:3, 2] >= math.cos(self.cone)
        return inside

    def status(self, robot: Robot, q) -> np.ndarray:
        """Extrapolation guard for q ``(N, dof)``: int ``(N,)``, 0 inside, else the OR of
        :data:`OUTSIDE_JOINT_BOX` and :data:`OUTSIDE_TASK_REGION`."""
        q = robot.as_batch(q)
        # a continuous joint's value wraps, so its box bounds sampling only
        beyond = ((q < self.joint_lower) | (q > self.joint_upper)) & ~robot.continuous
        out = np.where(np.any(beyond, axis=1), OUTSIDE_JOINT_BOX, 0)
        if self.has_task_region:
            out |= np.where(self.task_inside(robot, robot.fk(q)), 0, OUTSIDE_TASK_REGION)
        return out.astype(np.int64)

    def to_dict(self) -> dict:
        """JSON form (radians, the robot's length unit), stored in datasets and models. A rejection
        region's form has no method keys (it is the form written before task regions existed)."""
        doc = {"joint_lower": self.joint_lower.tolist(), "joint_upper": self.joint_upper.tolist(),
               "reference_q": self.reference_q.tolist(), "radius": self.radius,
               "box": None if self.box is None else self.box.tolist(), "cone": self.cone,
               "min_sigma": self.min_sigma}
        if self.method != "rejection":
            doc.update(method=self.method, self_motion=self.self_motion, jitter=self.jitter)
        return doc

    @classmethod
    def from_dict(cls, doc: dict, dof: int) -> "Region":
        """Inverse of :meth:`to_dict` for a robot of ``dof`` joints. ValueError saying what is wrong
        if the stored form is damaged (missing keys, wrong lengths, non-finite or out-of-range
        values), since a region read back guards every prediction; callers name the file."""
        if not isinstance(doc, dict):
            raise ValueError(f"it is a {type(doc).__name__}, not a mapping")
        try:
            lower, upper, reference = (_stored_vector(doc[key], dof, key)
                                       for key in ("joint_lower", "joint_upper", "reference_q"))
            if np.any(lower > upper):
                raise ValueError("joint_lower exceeds joint_upper")
            box = None
            if doc.get("box") is not None:
                box = np.asarray(doc["box"], np.float64)
                if box.shape != (3, 2) or not np.isfinite(box).all() or np.any(box[:, 0] > box[:, 1]):
                    raise ValueError("box is not three finite [lower, upper] pairs")
            return cls(lower, upper, reference, _stored_float(doc, "radius", math.inf, low_open=True), box,
                       _stored_float(doc, "cone", math.pi, low_open=True), _stored_float(doc, "min_sigma", math.inf),
                       _method(doc.get("method", "rejection")), _stored_float(doc, "self_motion", math.pi) or 0.0,
                       _stored_float(doc, "jitter", math.pi) or 0.0)
        except (KeyError, TypeError) as exc:
            raise ValueError(f"{type(exc).__name__}: {exc}") from exc


def _stored_vector(value, dof: int, key: str) -> np.ndarray:
    vector = np.asarray(value, np.float64)
    if vector.shape != (dof,) or not np.isfinite(vector).all():
        raise ValueError(f"{key} is not {dof} finite numbers")
    return vector


def _stored_float(doc: dict, key: str, high: float, low_open: bool = False) -> float | None:
    """``doc[key]`` as a finite float in [0, high] ((0, high] with ``low_open``), or None if absent."""
    value = doc.get(key)
    if value is None:
        return None
    if isinstance(value, bool):
        raise ValueError(f"{key} is {value!r}, not a number")
    number = float(value)
    if not math.isfinite(number) or not (0 < number if low_open else 0 <= number) or not number <= high:
        raise ValueError(f"{key} {number!r} is outside {'(' if low_open else '['}0, {high:g}]")
    return number


def _method(value) -> str:
    if value not in METHODS:
        raise ValueError(f"unknown method {value!r}")
    return value


def full_region(robot: Robot) -> Region:
    """The whole joint box (the thesis' sampling), no task region."""
    return Region(robot.lower.copy(), robot.upper.copy(), robot.home.copy())


def _joint_box(robot: Robot, joints, where: str) -> tuple[np.ndarray, np.ndarray]:
    """The region's joint bounds ``(dof,)`` each: ``joints_deg`` ([min, max] or null per joint, inside
    the joint limits) over the robot's limits."""
    lower, upper = robot.lower.copy(), robot.upper.copy()
    if joints is None:
        return lower, upper
    if not isinstance(joints, list) or len(joints) != robot.dof:
        raise IkpipeError(f"{where}.joints_deg must list {robot.dof} entries, [min, max] or null per joint")
    for i, (entry, joint) in enumerate(zip(joints, robot.joints)):
        if entry is None:
            continue
        if not (isinstance(entry, list) and len(entry) == 2):
            raise IkpipeError(f"{where}.joints_deg[{i}] must be [min, max] or null, got {entry!r}")
        lo, hi = (_to_internal(number_field(v, f"{where}.joints_deg[{i}]"), joint.revolute) for v in entry)
        if not lo < hi:
            raise IkpipeError(f"{where}.joints_deg[{i}]: the minimum must be below the maximum")
        if not joint.continuous and (lo < joint.lower - 1e-12 or hi > joint.upper + 1e-12):
            raise IkpipeError(f"{where}.joints_deg[{i}] = {entry} leaves joint {i + 1}'s limits; "
                              "keep the box inside them")
        lower[i], upper[i] = lo, hi
    return lower, upper


def _reference(robot: Robot, ref, where: str) -> np.ndarray:
    """The reference configuration ``(dof,)`` (rad or length unit): ``reference_deg``, else home."""
    if ref is None:
        return robot.home.copy()
    if not isinstance(ref, list) or len(ref) != robot.dof:
        raise IkpipeError(f"{where}.reference_deg must list {robot.dof} joint values")
    return np.array([_to_internal(number_field(v, f"{where}.reference_deg[{i}]"), j.revolute)
                     for i, (v, j) in enumerate(zip(ref, robot.joints))])


def _tcp_box(robot: Robot, box, where: str) -> np.ndarray:
    """The TCP box ``(3, 2)``: [lo, hi] offsets from the reference TCP per axis (length unit)."""
    try:
        box = np.asarray(box, dtype=np.float64)
    except (TypeError, ValueError):
        box = None
    if box is None or box.shape != (3, 2) or not np.all(np.isfinite(box)) or np.any(box[:, 0] > box[:, 1]):
        raise IkpipeError(f"{where}.box must be [[x_lo, x_hi], [y_lo, y_hi], [z_lo, z_hi]] offsets from the "
                          f"reference TCP ({robot.length_unit}), each lo <= hi")
    return box


def region_from_spec(robot: Robot, spec, where: str = "region") -> Region:
    """Validate a region spec (module docstring; degrees for revolute joints) for ``robot``."""
    if not isinstance(spec, dict):
        raise IkpipeError(f"{where} must be a mapping with keys from {', '.join(SPEC_KEYS)}")
    unknown = sorted(set(spec) - set(SPEC_KEYS))
    if unknown:
        raise IkpipeError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(SPEC_KEYS)}")
    lower, upper = _joint_box(robot, spec.get("joints_deg"), where)
    reference = _reference(robot, spec.get("reference_deg"), where)
    radius = spec.get("radius")
    if radius is not None:
        radius = number_field(radius, f"{where}.radius")
        if radius <= 0:
            raise IkpipeError(f"{where}.radius must be > 0 ({robot.length_unit}), got {radius}")
    cone = spec.get("cone_deg")
    if cone is not None:
        cone = number_field(cone, f"{where}.cone_deg")
        if not 0 < cone <= 180:
            raise IkpipeError(f"{where}.cone_deg must be in (0, 180], got {cone}")
    if spec.get("master_workspace") is not None:
        if spec.get("box") is not None:
            raise IkpipeError(f"{where}: master_workspace bounds the TCP by a ball; give radius (or nothing) "
                              "instead of box")
        offset, angle = _master_workspace(robot, spec["master_workspace"], f"{where}.master_workspace")
        radius, cone = max(radius or 0.0, offset), max(cone or 0.0, math.degrees(angle))
    radius, cone = _with_margin(spec, radius, "margin", where), _with_margin(spec, cone, "margin_deg", where)
    for bound, what, given in ((radius, "TCP motion", "radius or margin"), (cone, "rotation", "cone_deg or margin_deg")):
        if bound == 0:   # only a master workspace that commands no motion leaves a zero bound
            raise IkpipeError(f"{where}.master_workspace commands no {what}, so the region would hold only the "
                              f"reference; give {given}, or amplitude_deg that moves the master")
    if cone is not None:
        cone = math.radians(min(cone, 180.0))
    box = None if spec.get("box") is None else _tcp_box(robot, spec["box"], where)
    min_sigma = spec.get("min_sigma")
    if min_sigma is not None:
        min_sigma = number_field(min_sigma, f"{where}.min_sigma")
        if min_sigma < 0:
            raise IkpipeError(f"{where}.min_sigma must be >= 0, got {min_sigma}")
    method = spec.get("method", "task")
    if method not in METHODS:
        raise IkpipeError(f"{where}.method must be one of {', '.join(METHODS)}, got {method!r}")
    if method == "task" and radius is None and box is None and cone is None:
        raise IkpipeError(f"{where}: a task region (method: task) needs radius, box or cone_deg around the "
                          "reference pose; give one, or method: rejection for a joint box alone")
    extras = {key: spec.get(key) for key in ("self_motion_deg", "jitter_deg") if spec.get(key) is not None}
    if extras and method != "task":
        raise IkpipeError(f"{where}: {', '.join(extras)} applies to method: task only")
    self_motion, jitter = (math.radians(_bounded(spec.get(key, default), f"{where}.{key}", 180.0))
                           for key, default in (("self_motion_deg", DEFAULT_SELF_MOTION_DEG),
                                                ("jitter_deg", DEFAULT_JITTER_DEG)))
    if method != "task":
        self_motion = jitter = 0.0
    region = Region(lower, upper, reference, radius, box, cone, min_sigma, method, self_motion, jitter)
    if np.any((reference < lower) | (reference > upper)):
        raise IkpipeError(f"{where}: the reference configuration lies outside the region's joint box; "
                          "widen joints_deg or move reference_deg")
    return region


def _master_workspace(robot: Robot, spec, where: str) -> tuple[float, float]:
    """The largest TCP offset (robot unit) and rotation (rad) a teleop master's declared joint box
    commands of ``robot`` (:func:`ikpipe.teleop.workspace_bounds`)."""
    if not isinstance(spec, dict) or set(spec) != set(MASTER_WORKSPACE_KEYS):
        raise IkpipeError(f"{where} must be a mapping with exactly the keys {', '.join(MASTER_WORKSPACE_KEYS)}, "
                          f"got {spec!r}")
    master = load_robot(spec["robot"])
    amplitude = spec["amplitude_deg"]
    if not isinstance(amplitude, list) or len(amplitude) != master.dof:
        raise IkpipeError(f"{where}.amplitude_deg must list {master.dof} values, one per {master.name} joint")
    amplitude = np.array([_to_internal(number_field(v, f"{where}.amplitude_deg[{i}]", 360.0, "deg"), joint.revolute)
                          for i, (v, joint) in enumerate(zip(amplitude, master.joints))])
    scale = number_field(spec["motion_scale"], f"{where}.motion_scale")
    if scale <= 0:
        raise IkpipeError(f"{where}.motion_scale must be > 0, got {spec['motion_scale']!r}")
    angles = spec["base_rotation_deg"]
    if not isinstance(angles, list) or len(angles) != 3:
        raise IkpipeError(f"{where}.base_rotation_deg must list three angles (x, y, z), got {angles!r}")
    angles = [number_field(v, f"{where}.base_rotation_deg[{i}]", 360.0, "deg") for i, v in enumerate(angles)]
    from scipy.spatial.transform import Rotation   # lazily: its import costs 0.4 s
    rotation = Rotation.from_euler("xyz", angles, degrees=True).as_matrix()
    return workspace_bounds(master, amplitude, scale * unit_factor(master, robot), rotation)


def _with_margin(spec, bound: float | None, key: str, where: str) -> float | None:
    """``bound`` grown by the spec's margin ``key`` (>= 0); a margin needs a bound to grow."""
    if spec.get(key) is None:
        return bound
    margin = number_field(spec[key], f"{where}.{key}")
    if margin < 0:
        raise IkpipeError(f"{where}.{key} must be >= 0, got {spec[key]!r}")
    if bound is None:
        what = "radius or master_workspace" if key == "margin" else "cone_deg or master_workspace"
        raise IkpipeError(f"{where}.{key} grows the task region's bound; give {what} with it")
    return bound + margin


def _bounded(value, where: str, most: float) -> float:
    number = number_field(value, where)
    if not 0 <= number <= most:
        raise IkpipeError(f"{where} must be from 0 to {most:g} deg, got {value!r}")
    return number


def _to_internal(value: float, revolute: bool) -> float:
    return math.radians(value) if revolute else value


def describe(region: Region, robot: Robot) -> str:
    """One line for logs and reports, in degrees and the robot's unit."""
    parts = []
    for i, joint in enumerate(robot.joints):
        lo, hi = region.joint_lower[i], region.joint_upper[i]
        if (lo, hi) != (joint.lower, joint.upper) and math.isfinite(lo):
            scale = 180 / math.pi if joint.revolute else 1.0
            parts.append(f"q{i + 1} in [{lo * scale:.4g}, {hi * scale:.4g}]")
    if region.radius is not None:
        parts.append(f"TCP within {region.radius:g} {robot.length_unit} of the reference's")
    if region.box is not None:
        parts.append(f"TCP offset in box {region.box.tolist()} {robot.length_unit}")
    if region.cone is not None:
        parts.append(f"tool axis within {math.degrees(region.cone):g} deg of the reference's")
    if region.min_sigma is not None:
        parts.append(f"sigma_min(J) >= {region.min_sigma:g}")
    if region.method == "task":
        motion = (f"self-motion <= {math.degrees(region.self_motion):g} deg, "
                  if redundancy(robot, region) else "")
        parts.append(f"reached from the reference ({motion}jitter {math.degrees(region.jitter):g} deg)")
    return "; ".join(parts) or "the whole joint box"
