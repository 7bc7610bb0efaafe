"""URDF robots: the serial chain from a base link to a tip link, converted exactly into a
standard-DH robot file with a constant base and tool transform.

Every serial chain of revolute and prismatic joints admits standard DH parameters once the
base frame (frame 0: z along the first joint axis) and the tool frame (the tip link relative to
the last DH frame) are free rigid transforms, so a URDF robot runs on the same fast DH code as
the bundled ones. :func:`urdf_to_robot_yaml` writes that robot as the text of an ikpipe robot
file (``base``/``tool`` fields): datasets and models store it as their robot file and rebuild the
very same robot (the same ``kinematics_hash``) without the URDF.

The URDF is read with the standard library's XML parser (expat, which refuses entity-expansion
bombs); only the kinematic elements are read: ``link@name``, ``joint@name@type``, ``parent``,
``child``, ``origin@xyz@rpy``, ``axis@xyz``, ``limit@lower@upper`` and ``mimic``. Lengths are
metres in the URDF and the robot's length unit in the result.

The conversion, at q = 0, with every joint axis as a line in base-link coordinates: frame i-1's z
is joint i's axis, frame i's x the common normal of axes i and i+1 (when they intersect, their
cross product; when parallel, the perpendicular through frame i-1's origin, so d_i = 0; when they
coincide, frame i-1's x), and the last frame's origin is the foot of the tip on the last axis's
normal, its z turned as close to the tip's z as an x-rotation allows, which makes the tool
transform the identity for a tip placed the DH way.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .errors import IkpipeError
from .fileio import read_bounded

MAX_URDF_BYTES = 20_000_000
"""Largest URDF read (bytes): kinematic URDFs are a few kB, ones with inline geometry a few MB."""

PARALLEL_SIN = 1e-5
"""Consecutive axes whose directions differ by less than this (sine of the angle) are made
parallel: their common normal would lie ~1/sin link lengths away, where DH numbers lose their
precision. URDFs write π/2 as 1.5708 (3.7e-6 off) or 1.570796327 (2e-10 off) where they mean
parallel axes; the conversion then differs from the literal file by up to that angle times a
link length. Axes further from parallel whose common normal is over 100 m away are refused."""

SNAP = 1e-9
"""DH angles within this (rad) of a multiple of 90° become that multiple, lengths within this times
the chain's size become 0, and a base or tool transform within them of the identity becomes it:
the rounding residues of the conversion and of URDFs' π/2 written as 1.57079632679, which would
cost the DH code's folded fast paths (a twist of exactly 0 or ±90°, a zero length)."""

MAX_DH_LENGTH_M = 100.0
"""Largest DH length a conversion may produce (metres), the robot file's limit."""

MOVING = ("revolute", "continuous", "prismatic")


def transform(xyz, rpy) -> np.ndarray:
    """4×4 rigid transform of a URDF origin: translation ``xyz`` ``(3,)``, rotation
    Rz(yaw)·Ry(pitch)·Rx(roll) for ``rpy`` = (roll, pitch, yaw) in radians."""
    (cr, sr), (cp, sp), (cy, sy) = ((math.cos(v), math.sin(v)) for v in rpy)
    out = np.eye(4)
    out[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                   [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                   [-sp, cp * sr, cp * cr]]
    out[:3, 3] = xyz
    return out


def rpy_of(rot: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians of a rotation ``(3, 3)``, the inverse of :func:`transform`."""
    pitch = math.atan2(-rot[2, 0], math.hypot(rot[0, 0], rot[1, 0]))
    if math.hypot(rot[0, 0], rot[1, 0]) < 1e-12:        # gimbal lock: the yaw is folded into the roll
        return math.atan2(-rot[1, 2], rot[1, 1]), pitch, 0.0
    return math.atan2(rot[2, 1], rot[2, 2]), pitch, math.atan2(rot[1, 0], rot[0, 0])


# -- reading ------------------------------------------------------------------------------------

def _read(path: Path) -> ET.Element:
    data = read_bounded(path, "URDF", MAX_URDF_BYTES, kind="a .urdf file (without inline geometry)",
                        missing="give the path to a .urdf file")
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise IkpipeError(f"URDF {path} is not well-formed XML ({exc}); fix the file (xacro files must "
                          "be expanded first: xacro arm.urdf.xacro > arm.urdf)") from None
    if root.tag != "robot":
        raise IkpipeError(f"URDF {path}: the root element is <{root.tag}>, not <robot>; give a URDF file")
    return root


def _floats(element, attribute: str, default: str, count: int, where: str) -> list[float]:
    text = default if element is None else element.get(attribute, default)
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise IkpipeError(f"{where}: {attribute}={text!r} must be {count} finite numbers separated by spaces")
    return values


class _Joint:
    """One URDF joint: type, parent and child link, origin (4×4, metres), unit axis, limits."""

    def __init__(self, element: ET.Element, where: str):
        self.name = element.get("name", "")
        self.where = f"{where}: joint {self.name!r}"
        self.type = element.get("type", "")
        links = []
        for tag in ("parent", "child"):
            found = element.find(tag)
            if found is None or not found.get("link"):
                raise IkpipeError(f"{self.where} has no <{tag} link=\"...\"/>; every joint names its parent "
                                  "and child link")
            links.append(found.get("link"))
        self.parent, self.child = links
        origin = element.find("origin")
        self.origin = transform(_floats(origin, "xyz", "0 0 0", 3, f"{self.where} <origin>"),
                                _floats(origin, "rpy", "0 0 0", 3, f"{self.where} <origin>"))
        axis = np.array(_floats(element.find("axis"), "xyz", "1 0 0", 3, f"{self.where} <axis>"))
        norm = float(np.linalg.norm(axis))
        if self.type in MOVING and norm < 1e-9:
            raise IkpipeError(f"{self.where}: <axis xyz=...> is the zero vector; give the joint's axis direction")
        self.axis = axis / norm if norm else axis
        self.mimic = element.find("mimic") is not None
        limit = element.find("limit")
        self.limits = None if limit is None else (
            _floats(limit, "lower", "0", 1, f"{self.where} <limit>")[0],
            _floats(limit, "upper", "0", 1, f"{self.where} <limit>")[0])


def _chain(root: ET.Element, where: str, base: str | None, tip: str | None) -> tuple[str, str, list[_Joint]]:
    """The joints from ``base`` down to ``tip`` (defaults: the root link, the only leaf)."""
    links = [link.get("name", "") for link in root.findall("link")]
    if not links:
        raise IkpipeError(f"{where}: no <link> elements; a URDF lists its links and the joints between them")
    joints = [_Joint(element, where) for element in root.findall("joint")]
    known = set(links)
    by_child: dict[str, _Joint] = {}
    for joint in joints:
        for link in (joint.parent, joint.child):
            if link not in known:
                raise IkpipeError(f"{joint.where} names link {link!r}, which is not a <link> of the file; "
                                  "fix the name or add the link")
        if joint.child in by_child:
            raise IkpipeError(f"{where}: link {joint.child!r} is the child of two joints ({by_child[joint.child].name!r}"
                              f" and {joint.name!r}); a URDF is a tree")
        by_child[joint.child] = joint
    _check_no_loop(by_child, where)
    parents = {j.parent for j in joints}
    roots = [link for link in links if link not in by_child]
    leaves = [link for link in links if link not in parents]

    def pick(given, candidates, what, option):
        if given is not None:
            if given not in known:
                raise IkpipeError(f"{where}: unknown link {given!r} given as the {what}; the links are "
                                  f"{_names(links)}")
            return given
        if len(candidates) != 1:
            raise IkpipeError(f"{where} has {len(candidates)} {what} candidates ({_names(candidates)}); "
                              f"choose the {what} link with {option}")
        return candidates[0]

    base = pick(base, roots, "base", "base=... (--base)")
    tip = pick(tip, leaves, "tip", "tip=... (--tip)")
    chain, link = [], tip
    while link != base:
        if link not in by_child:
            raise IkpipeError(f"{where}: no chain from base link {base!r} down to tip link {tip!r} ({tip!r} is not "
                              f"below {base!r} in the link tree); choose a base above the tip")
        chain.append(by_child[link])
        link = by_child[link].parent
    chain.reverse()
    for joint in chain:
        if joint.type not in MOVING + ("fixed",):
            raise IkpipeError(f"{joint.where} is a {joint.type or 'typeless'} joint; ikpipe reads serial chains of "
                              "revolute, continuous, prismatic and fixed joints: choose a base and tip around "
                              "such a chain")
        if joint.mimic and joint.type != "fixed":
            raise IkpipeError(f"{joint.where} mimics another joint; ikpipe's joints move independently: choose "
                              "a chain without mimic joints or make the joint fixed")
    if not any(j.type in MOVING for j in chain):
        raise IkpipeError(f"{where}: the chain from {base!r} to {tip!r} has no moving joint; choose a longer chain")
    return base, tip, chain


def _check_no_loop(by_child: dict[str, _Joint], where: str) -> None:
    """IkpipeError naming a kinematic loop: a link that is its own ancestor. Every link has at most one
    parent here, so walking up from a link either reaches a root or comes back to a link of the walk;
    without this check the walk from the tip to the base would never end (its chain growing until the
    memory is gone)."""
    rooted: set[str] = set()   # links whose walk up is known to reach a root
    for start in by_child:
        walk: list[str] = []
        seen: set[str] = set()   # the walk's links, for a constant-time test on a long chain
        link = start
        while link in by_child and link not in rooted:
            if link in seen:
                loop = walk[walk.index(link):][::-1]   # from the link down to its own child
                path = " -> ".join(repr(name) for name in [link, *loop[:-1], link])
                joints = ", ".join(repr(by_child[name].name) for name in loop)
                raise IkpipeError(f"{where}: link {link!r} is its own ancestor ({path}, through joints {joints}): "
                                  "a kinematic loop; a URDF is a tree: give one of these joints another parent link")
            walk.append(link)
            seen.add(link)
            link = by_child[link].parent
        rooted.update(walk)


def _names(names: list[str], shown: int = 12) -> str:
    more = f", … ({len(names) - shown} more)" if len(names) > shown else ""
    return ", ".join(repr(n) for n in names[:shown]) + more


# -- the DH conversion --------------------------------------------------------------------------

def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _dh_step(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """A = Rz(θ) Tz(d) Tx(a) Rx(α), 4×4."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]])


def _angle(a: np.ndarray, b: np.ndarray, about: np.ndarray) -> float:
    """Angle (rad) turning unit vector ``a`` into ``b``, both perpendicular to ``about``."""
    return math.atan2(float(np.cross(a, b) @ about), float(a @ b))


def _snap_angle(x: float) -> float:
    quarter = round(x / (math.pi / 2))
    return quarter * (math.pi / 2) if abs(x - quarter * (math.pi / 2)) < SNAP else x


def _perpendicular(v: np.ndarray, z: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Unit part of ``v`` perpendicular to unit ``z`` (of ``fallback`` when v lies along z)."""
    p = v - (v @ z) * z
    return _unit(p) if np.linalg.norm(p) > 1e-6 else _unit(fallback - (fallback @ z) * z)


def _dh(axes: list[tuple[np.ndarray, np.ndarray]], tip: np.ndarray, snap_length: float):
    """DH table of a chain: ``axes`` [(point (3,), unit direction (3,))] of each moving joint and the
    tip pose ``(4, 4)`` at q = 0, base-link coordinates → (base (4, 4), [(θ, d, a, α)] at q = 0,
    tool (4, 4)). Frame i-1's z is axis i; see the module docstring for the other choices."""
    point, z = axes[0]
    origin = point - (point @ z) * z                    # the base origin's foot on axis 1
    x = _perpendicular(np.array([1.0, 0.0, 0.0]), z, np.array([0.0, 1.0, 0.0]))
    base = np.eye(4)
    base[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    base[:3, 3] = origin
    frame, table = base, []
    for i in range(len(axes)):
        o, x, z = frame[:3, 3], frame[:3, 0], frame[:3, 2]
        if i + 1 < len(axes):
            p_next, z_next = axes[i + 1]
            w = p_next - o
            normal = np.cross(z, z_next)
            sin = float(np.linalg.norm(normal))
            if sin > PARALLEL_SIN:
                b, wz, wn = float(z @ z_next), float(w @ z), float(w @ z_next)
                foot = p_next + ((b * wz - wn) / sin**2) * z_next        # on axis i+1
                gap = foot - o - ((foot - o) @ z) * z
                x_new = _unit(gap) if np.linalg.norm(gap) > snap_length else normal / sin
            else:
                foot = o + (w - (w @ z) * z)                            # the perpendicular through o
                x_new = _unit(foot - o) if np.linalg.norm(foot - o) > snap_length else x
            z_target = z_next
        else:                                            # last frame: towards the tip
            v = tip[:3, 3] - o
            gap = v - (v @ z) * z
            x_new = _unit(gap) if np.linalg.norm(gap) > snap_length else _perpendicular(tip[:3, 0], z, tip[:3, 1])
            foot = tip[:3, 3]
            z_target = tip[:3, 2]
        step = foot - o
        theta, alpha = _snap_angle(_angle(x, x_new, z)), _snap_angle(_angle(z, z_target, x_new))
        d, a = float(step @ z), float(step @ x_new)
        d, a = (0.0 if abs(d) < snap_length else d), (0.0 if abs(a) < snap_length else a)
        table.append((theta, d, a, alpha))
        frame = frame @ _dh_step(theta, d, a, alpha)
    return base, table, np.linalg.solve(frame, tip)


def _is_identity(t: np.ndarray, snap_length: float) -> bool:
    return bool(np.abs(t[:3, :3] - np.eye(3)).max() < SNAP and np.abs(t[:3, 3]).max() < snap_length)


# -- the robot file -------------------------------------------------------------------------------

def _num(x: float) -> str:
    """A float as YAML 1.1 reads it back exactly (PyYAML needs a dot in '1.0e-05')."""
    text = repr(float(x) + 0.0)
    return text.replace("e", ".0e") if "e" in text and "." not in text else text


def _transform_yaml(key: str, t: np.ndarray) -> str:
    rpy = rpy_of(t[:3, :3])
    xyz = ", ".join(_num(v) for v in t[:3, 3])
    return f"{key}: {{xyz: [{xyz}], rpy_deg: [{', '.join(_num(math.degrees(v)) for v in rpy)}]}}\n"


def is_urdf_path(name_or_path: str | Path) -> bool:
    """Whether a robot argument names a URDF file (suffix ``.urdf``, any case) rather than a robot file
    or a bundled robot."""
    return Path(str(name_or_path)).suffix.lower() == ".urdf"


def chain_ends(path: str | Path, *, base: str | None = None, tip: str | None = None) -> tuple[ET.Element, str, str]:
    """The parsed URDF at ``path`` (its root element) and the names of its chain's base and tip links
    (defaults as :func:`urdf_to_robot_yaml` resolves them: the root link, the only leaf); IkpipeError as there."""
    path = Path(path)
    root = _read(path)
    base, tip, _ = _chain(root, f"URDF {path}", base, tip)
    return root, base, tip


def urdf_to_robot_yaml(path: str | Path, *, base: str | None = None, tip: str | None = None,
                       task=None, length_unit: str = "m", unit_m: float = 1.0, name: str | None = None) -> str:
    """The ikpipe robot file (YAML text, standard DH with ``base``/``tool``) of the URDF at ``path``'s
    chain from link ``base`` (default: the root link) to link ``tip`` (default: the only leaf).

    ``task``: the task rows (default all six); ``length_unit``/``unit_m``: the robot's length unit and
    its size in metres (URDF lengths are metres); ``name``: the robot's name (default the URDF's).
    Continuous joints get limits [-π, π], used for
    sampling. IkpipeError for malformed XML, an unknown link, no chain between base and tip, and
    floating, planar or mimic joints on the chain.
    """
    path = Path(path)
    root = _read(path)
    where = f"URDF {path}"
    base, tip, chain = _chain(root, where, base, tip)
    pose = np.eye(4)                                     # base-link coordinates at q = 0
    axes, moving = [], []
    for joint in chain:
        pose = pose @ joint.origin
        if joint.type in MOVING:
            axes.append((pose[:3, 3] / unit_m, pose[:3, :3] @ joint.axis))
            moving.append(joint)
    pose = pose.copy()
    pose[:3, 3] /= unit_m
    size = max([1.0, *(float(np.abs(p).max()) for p, _ in axes), float(np.abs(pose[:3, 3]).max())])
    base_t, table, tool = _dh(axes, pose, SNAP * size)
    for t in (base_t, tool):
        t[:3, 3][np.abs(t[:3, 3]) < SNAP * size] = 0.0
    limit = MAX_DH_LENGTH_M / unit_m
    name = root.get("name", "") if name is None else name
    lines = [f"# converted by ikpipe from {path.name!r}: the chain from link {base!r} to link {tip!r}\n",
             f"name: {_quoted(name)}\n",
             f"description: {_quoted(f'URDF {path.name}, links {base} to {tip}')}\n",
             "convention: standard-dh\n", f"length_unit: {length_unit}\n",
             f"task: [{', '.join(task or ('x', 'y', 'z', 'wx', 'wy', 'wz'))}]\n"]
    if not _is_identity(base_t, SNAP * size):
        lines.append(_transform_yaml("base", base_t))
    if not _is_identity(tool, SNAP * size):
        lines.append(_transform_yaml("tool", tool))
    home, entries = [], []
    for joint, (theta, d, a, alpha) in zip(moving, table):
        if max(abs(d), abs(a)) > limit:
            raise IkpipeError(f"{joint.where}: its axis and the next are nearly but not exactly parallel, which "
                              f"puts their common normal {max(abs(d), abs(a)) * unit_m:.3g} m away; make them "
                              "exactly parallel (e.g. rpy 1.5707963267948966, not 1.5708) or clearly not")
        if joint.type == "continuous":
            lower, upper = -math.pi, math.pi
        elif joint.limits is None or not joint.limits[0] < joint.limits[1]:
            raise IkpipeError(f"{joint.where} needs <limit lower=\"...\" upper=\"...\"/> with lower < upper "
                              f"(got {joint.limits}); give its range")
        else:
            lower, upper = joint.limits
        if joint.type == "prismatic":
            lower, upper = lower / unit_m, upper / unit_m
            entries.append(f"  - {{type: prismatic, a: {_num(a)}, alpha_deg: {_num(math.degrees(alpha))}, "
                           f"theta_deg: {_num(math.degrees(theta))}, offset: {_num(d)}, "
                           f"min: {_num(lower)}, max: {_num(upper)}}}   # {joint.name!r}\n")
            home.append(0.0 if lower <= 0.0 <= upper else (lower + upper) / 2)
        else:
            entries.append(f"  - {{type: revolute, a: {_num(a)}, alpha_deg: {_num(math.degrees(alpha))}, "
                           f"d: {_num(d)}, offset_deg: {_num(math.degrees(theta))}, "
                           f"min_deg: {_num(math.degrees(lower))}, max_deg: {_num(math.degrees(upper))}"
                           f"{', continuous: true' if joint.type == 'continuous' else ''}}}   # {joint.name!r}\n")
            home.append(0.0 if lower <= 0.0 <= upper else math.degrees((lower + upper) / 2))
    lines.append(f"home_deg: [{', '.join(_num(v) for v in home)}]\n")
    lines.append("joints:\n")
    return "".join(lines + entries)


def _quoted(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def robot_to_urdf(robot, unit_m: float = 1.0) -> str:
    """A URDF (text) of a :class:`~ikpipe.kinematics.Robot` whose lengths are in units of ``unit_m``
    metres: links ``base_link``, ``link1`` … ``link<n>`` (link i moves with joint i, its frame is DH
    frame i-1 turned by joint i) and ``tool`` (the pose :meth:`Robot.fk` returns).

    Joint i's origin is Tx(a_{i-1})·Rx(α_{i-1})·Tz(d_i)·Rz(offset_i) for a revolute joint and
    Tx(a_{i-1})·Rx(α_{i-1})·Rz(θ_i)·Tz(offset_i) for a prismatic one, its axis z (the first joint's
    origin starts from the base transform, the tool joint's is Tx(a_n)·Rx(α_n)·tool).
    """
    def origin(t: np.ndarray) -> str:
        xyz = " ".join(repr(float(v) * unit_m + 0.0) for v in t[:3, 3])
        return f'<origin xyz="{xyz}" rpy="{" ".join(repr(v + 0.0) for v in rpy_of(t[:3, :3]))}"/>'

    out = [f'<?xml version="1.0"?>\n<!-- {robot.name}: written by ikpipe.urdf.robot_to_urdf from its DH robot '
           f'file (lengths in metres) -->\n<robot name="{robot.name}">\n  <link name="base_link"/>\n']
    before = robot.base
    for i, joint in enumerate(robot.joints, start=1):
        if joint.revolute:
            here = before @ _dh_step(joint.offset, joint.d, 0.0, 0.0)
            kind = "continuous" if joint.continuous else "revolute"
            scale = 1.0
        else:
            here = before @ _dh_step(joint.theta, joint.offset, 0.0, 0.0)
            kind, scale = "prismatic", unit_m
        limit = "" if joint.continuous else (f'\n    <limit lower="{joint.lower * scale!r}" upper="{joint.upper * scale!r}" '
                                              'effort="100" velocity="1"/>')
        parent = "base_link" if i == 1 else f"link{i - 1}"
        out.append(f'  <link name="link{i}"/>\n  <joint name="joint{i}" type="{kind}">\n    <parent link="{parent}"/>'
                   f'\n    <child link="link{i}"/>\n    {origin(here)}\n    <axis xyz="0 0 1"/>{limit}\n  </joint>\n')
        before = _dh_step(0.0, 0.0, joint.a, joint.alpha)
    out.append(f'  <link name="tool"/>\n  <joint name="tool_joint" type="fixed">\n    <parent link="link{robot.dof}"/>'
               f'\n    <child link="tool"/>\n    {origin(before @ robot.tool)}\n  </joint>\n</robot>\n')
    return "".join(out)
