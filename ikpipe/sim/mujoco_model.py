"""A robot as a MuJoCo model: the arm whose servos the physics loop drives (:mod:`ikpipe.sim.loop`).

The model is compiled from a URDF by MuJoCo's own URDF importer, so its kinematics are a second,
independent implementation of the robot's chain; :func:`build_arm` checks that MuJoCo's base-to-tip
pose equals :meth:`~ikpipe.kinematics.Robot.fk` before anything is simulated.

- A URDF robot is simulated from its URDF, with the masses and inertias of its ``<inertial>``
  elements (``inertia: urdf``); a moving link without one is refused unless ``inertia: default``.
- A robot file (DH table; the thesis gives no masses) is written as a URDF by
  :func:`ikpipe.urdf.robot_to_urdf` and every moving link gets the default inertia
  (:data:`DEFAULT_LINK`): a solid sphere of ``link_mass_kg`` and ``link_radius_m`` at the middle of the
  segment from its joint to the next one.

Visual and collision elements are dropped (the loop simulates no contacts, and their meshes are
rarely beside the URDF); fixed joints are kept as bodies, so the tip link is a body of the model.
Lengths are metres inside MuJoCo.
"""

from __future__ import annotations

import copy
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from ..errors import IkpipeError
from ..kinematics import Robot
from ..kinematics.robotfile import LENGTH_UNITS
from ..settings import SimSettings
from ..urdf import robot_to_urdf

DEFAULT_LINK = {key: SimSettings.model_fields[key].default for key in ("link_mass_kg", "link_radius_m")}
"""The inertia a link without one gets: a solid sphere of this mass and radius (``sim``'s defaults)."""

FK_TOLERANCE = 1e-9
"""Largest MuJoCo-versus-ikpipe TCP disagreement accepted, as a fraction of the arm's reach."""


@dataclass
class Arm:
    """A compiled MuJoCo arm. ``model``/``data``: mujoco.MjModel/MjData; ``qpos``/``dof`` ``(dof,)``: the
    qpos and dof addresses of the robot's joints in chain order; ``base``/``tip``: body ids;
    ``unit_m``: metres per robot length unit; ``inertia``: ``urdf`` when every link has its URDF's, else
    ``default`` (:func:`urdf_with_inertias`)."""

    model: object
    data: object
    qpos: np.ndarray
    dof: np.ndarray
    base: int
    tip: int
    unit_m: float
    inertia: str

    def tcp_pose(self) -> np.ndarray:
        """Tip pose ``(4, 4)`` in the base link's frame, in the robot's length unit (after mj_forward
        or a step)."""
        world_base = _pose(self.data, self.base)
        world_tip = _pose(self.data, self.tip)
        pose = np.linalg.solve(world_base, world_tip)
        pose[:3, 3] /= self.unit_m
        return pose


def _pose(data, body: int) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = data.xmat[body].reshape(3, 3)
    pose[:3, 3] = data.xpos[body]
    return pose


def urdf_with_inertias(robot: Robot, urdf: tuple[ET.Element, str, str] | None, inertia: str,
                       link: dict) -> tuple[str, str, str, str]:
    """The URDF MuJoCo compiles for ``robot``, its base and tip link names, and the inertia its links got.

    ``urdf`` None: the robot file's chain (:func:`robot_to_urdf`, links ``base_link`` … ``tool``),
    every moving link with the default inertia. Otherwise the robot's own URDF as (root element, base
    link, tip link) (:func:`ikpipe.urdf.chain_ends`; left unchanged); ``inertia`` ``urdf`` refuses a moving link without
    ``<inertial>``, ``default`` gives such links ``link``'s sphere.
    """
    if urdf is None:
        root = ET.fromstring(robot_to_urdf(robot, LENGTH_UNITS[robot.length_unit]))
        base, tip, inertia = "base_link", "tool", "default"
    else:
        element, base, tip = urdf
        root = copy.deepcopy(element)
    for element in list(root.iter()):
        for child in [c for c in element if c.tag in ("visual", "collision")]:
            element.remove(child)
    links = {link_el.get("name"): link_el for link_el in root.findall("link")}
    joints = root.findall("joint")
    moving = [j for j in joints if j.get("type") != "fixed"]
    for joint in moving:
        child = links[joint.find("child").get("link")]
        if child.find("inertial") is not None:
            continue
        if inertia != "default":
            raise IkpipeError(f"link {child.get('name')!r} of the URDF has no <inertial>, so it cannot be "
                              "simulated; add its mass and inertia to the URDF or set sim.inertia: default "
                              f"(a {link['link_mass_kg']} kg sphere per link)")
        child.append(_sphere_inertial(_segment_middle(child.get("name"), joints), link))
    extension = ET.SubElement(root, "mujoco")
    ET.SubElement(extension, "compiler", discardvisual="true", fusestatic="false", angle="radian")
    return ET.tostring(root, encoding="unicode"), base, tip, inertia


def _segment_middle(link_name: str, joints) -> np.ndarray:
    """Half the offset of the first joint whose parent is ``link_name`` (metres, link frame)."""
    for joint in joints:
        if joint.find("parent").get("link") == link_name:
            origin = joint.find("origin")
            xyz = [0.0, 0.0, 0.0] if origin is None else [float(v) for v in origin.get("xyz", "0 0 0").split()]
            return 0.5 * np.asarray(xyz)
    return np.zeros(3)


def _sphere_inertial(com: np.ndarray, link: dict) -> ET.Element:
    mass, radius = float(link["link_mass_kg"]), float(link["link_radius_m"])
    moment = 0.4 * mass * radius * radius
    inertial = ET.Element("inertial")
    ET.SubElement(inertial, "origin", xyz=" ".join(repr(float(v)) for v in com), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=repr(mass))
    ET.SubElement(inertial, "inertia", ixx=repr(moment), iyy=repr(moment), izz=repr(moment),
                  ixy="0", ixz="0", iyz="0")
    return inertial


def build_arm(robot: Robot, urdf: tuple[ET.Element, str, str] | None = None, *, inertia: str = "urdf", link: dict | None = None,
              timestep: float = 2e-4, gravity: bool = True, seed: int = 0) -> Arm:
    """Compile ``robot`` (its URDF as (root element, base, tip), or None for a robot file) into a MuJoCo :class:`Arm`.

    IkpipeError when a link has no inertia (see :func:`urdf_with_inertias`), when the URDF holds no
    chain from the base to the tip with the robot's joints, or when MuJoCo's tip pose differs from
    :meth:`Robot.fk` by more than :data:`FK_TOLERANCE` of the reach at the home and 3 random poses.
    """
    try:
        import mujoco
    except ImportError:
        raise IkpipeError("the physics loop needs MuJoCo; install it with pip install 'ikpipe[sim]'") from None

    text, base_name, tip_name, inertia = urdf_with_inertias(robot, urdf, inertia, link or DEFAULT_LINK)
    try:
        model = mujoco.MjModel.from_xml_string(text)
    except ValueError as exc:
        raise IkpipeError(f"MuJoCo cannot load the robot's URDF: {exc}; check the file with "
                          "`ikpipe robot`") from None
    model.opt.timestep = timestep
    if not gravity:
        model.opt.gravity[:] = 0.0
    data = mujoco.MjData(model)
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, base_name)
    tip = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, tip_name)
    if base < 0 or tip < 0:
        raise IkpipeError(f"MuJoCo's model of the URDF has no body {base_name if base < 0 else tip_name!r}; "
                          "give the base and tip links of the robot's chain (--base, --tip)")
    chain = []
    body = tip
    while body not in (base, 0):
        for j in range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body]):
            chain.append(j)
        body = model.body_parentid[body]
    chain.reverse()
    if len(chain) != robot.dof:
        raise IkpipeError(f"the URDF's chain from {base_name!r} to {tip_name!r} has {len(chain)} moving joints, "
                          f"the robot {robot.dof}; give the base and tip the robot was converted with")
    arm = Arm(model, data, np.array([model.jnt_qposadr[j] for j in chain]),
              np.array([model.jnt_dofadr[j] for j in chain]), base, tip, LENGTH_UNITS[robot.length_unit], inertia)
    _check_kinematics(arm, robot, seed)
    return arm


def _check_kinematics(arm: Arm, robot: Robot, seed: int) -> None:
    import mujoco

    rng = np.random.default_rng(seed)
    lower = np.where(np.isfinite(robot.lower), robot.lower, -math.pi)
    upper = np.where(np.isfinite(robot.upper), robot.upper, math.pi)
    poses = np.vstack([robot.home, rng.uniform(lower, upper, (3, robot.dof))])
    reach = max(1e-12, float(np.abs(robot.fk(poses)[:, :3, 3]).max()))
    for q in poses:
        arm.data.qpos[arm.qpos] = q
        mujoco.mj_kinematics(arm.model, arm.data)
        gap = np.abs(arm.tcp_pose() - robot.fk(q)[0])
        if gap[:3, 3].max() > FK_TOLERANCE * reach or gap[:3, :3].max() > FK_TOLERANCE:
            raise IkpipeError(f"MuJoCo's model of {robot.name} puts the tip {gap[:3, 3].max():.3g} "
                              f"{robot.length_unit} from ikpipe's at q = {np.round(np.degrees(q), 3).tolist()} deg; "
                              "the URDF and the robot file describe different arms (rebuild the robot file from "
                              "this URDF with `ikpipe robot`)")
    arm.data.qpos[:] = 0.0
    mujoco.mj_kinematics(arm.model, arm.data)
