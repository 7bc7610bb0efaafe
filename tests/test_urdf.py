"""URDF robots (ikpipe.urdf): pose, geometric Jacobian and DLS J† of the converted DH chain against
pinocchio (its own URDF parser and rigid-body algorithms), the shipped URDFs against their DH
files, and every refused URDF with its message."""

import math
import os
import tempfile
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO
from ikpipe.errors import IkpipeError
from ikpipe.kinematics import LENGTH_UNITS, Robot, load_robot
from ikpipe.urdf import robot_to_urdf

pin = pytest.importorskip("pinocchio")

ROBOTS = resources.files("ikpipe") / "robots"
LAMBDA = 0.05

PRISMATIC_ARM = """<?xml version="1.0"?>
<robot name="rpr_arm">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/><link name="flange"/>
  <joint name="turn" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0.05 -0.02 0.3" rpy="0 0 0.4"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="10" velocity="1"/>
  </joint>
  <joint name="slide" type="prismatic">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.1 0 0.05" rpy="0.3 -0.2 0.1"/><axis xyz="0 0.6 0.8"/>
    <limit lower="0.05" upper="0.45" effort="10" velocity="1"/>
  </joint>
  <joint name="wrist" type="revolute">
    <parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.08 0.12" rpy="1.5707963267948966 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1.8" upper="1.2" effort="10" velocity="1"/>
  </joint>
  <joint name="roll" type="continuous">
    <parent link="l3"/><child link="l4"/>
    <origin xyz="0.07 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
  </joint>
  <joint name="flange_mount" type="fixed">
    <parent link="l4"/><child link="flange"/>
    <origin xyz="0.04 0.01 -0.02" rpy="0.2 0.5 -0.7"/>
  </joint>
</robot>
"""
"""Revolute, prismatic along a rotated axis, a wrist, a continuous roll and an offset flange."""

BRANCHED_ARM = """<?xml version="1.0"?>
<robot name="branched6">
  <link name="world"/><link name="rail"/><link name="mount"/><link name="a1"/><link name="a2"/><link name="a2b"/>
  <link name="a3"/><link name="a4"/><link name="a5"/><link name="a6"/><link name="tcp"/><link name="camera"/>
  <joint name="rail_turn" type="revolute">
    <parent link="world"/><child link="rail"/>
    <origin xyz="1 2 0" rpy="0 0 0.3"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="mount_fix" type="fixed">
    <parent link="rail"/><child link="mount"/><origin xyz="0.2 -0.1 0.5" rpy="0.1 0.2 0.3"/>
  </joint>
  <joint name="j1" type="revolute">
    <parent link="mount"/><child link="a1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="a1"/><child link="a2"/>
    <origin xyz="0.05 0 0.2" rpy="-0.4 0.1 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
  <joint name="elbow_spacer" type="fixed">
    <parent link="a2"/><child link="a2b"/><origin xyz="0.35 0 0.02" rpy="0 0 0"/>
  </joint>
  <joint name="j3" type="revolute">
    <parent link="a2b"/><child link="a3"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="1" velocity="1"/>
  </joint>
  <joint name="j4" type="revolute">
    <parent link="a3"/><child link="a4"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="j5" type="revolute">
    <parent link="a4"/><child link="a5"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
  <joint name="j6" type="revolute">
    <parent link="a5"/><child link="a6"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="tcp_fix" type="fixed">
    <parent link="a6"/><child link="tcp"/><origin xyz="0.12 0.03 0.01" rpy="0.9 -0.3 1.2"/>
  </joint>
  <joint name="camera_fix" type="fixed">
    <parent link="a3"/><child link="camera"/><origin xyz="0 0.1 0" rpy="0 0 0"/>
  </joint>
</robot>
"""
"""A 6R arm on a turning rail: the chain starts at ``mount`` (not the root), its first axis is
0 0.6 0.8, joints 2 and 3 are parallel, 4-5-6 a spherical wrist, fixed joints inside the chain
and at the tool, and a second leaf (``camera``) so the tip must be named."""


def shipped(name: str) -> str:
    return str(ROBOTS / f"{name}.urdf")


def oracle(text: str, base: str, tip: str, chain: list[str], q: np.ndarray, other=None):
    """Pinocchio's tip pose ``(N, 4, 4)`` in ``base`` coordinates and the Jacobian ``(N, 6, dof)`` of the
    ``chain`` joints' velocities, tip velocity in base-frame axes. ``other``: values of joints
    outside the chain (they move the base but must not matter)."""
    model = pin.buildModelFromXML(text)
    data = model.createData()
    base_id, tip_id = model.getFrameId(base, pin.BODY), model.getFrameId(tip, pin.BODY)
    pose, jac = np.empty((len(q), 4, 4)), np.empty((len(q), 6, len(chain)))
    for k, row in enumerate(q):
        config = pin.neutral(model)
        for name, value in [*zip(chain, row), *(other or {}).items()]:
            joint = model.joints[model.getJointId(name)]
            if joint.nq == 2:        # continuous: (cos, sin)
                config[joint.idx_q:joint.idx_q + 2] = math.cos(value), math.sin(value)
            else:
                config[joint.idx_q] = value
        pin.computeJointJacobians(model, data, config)
        pin.updateFramePlacements(model, data)
        world_base = data.oMf[base_id].homogeneous
        pose[k] = np.linalg.inv(world_base) @ data.oMf[tip_id].homogeneous
        full = pin.getFrameJacobian(model, data, tip_id, pin.LOCAL_WORLD_ALIGNED)
        cols = [model.joints[model.getJointId(name)].idx_v for name in chain]
        rot_t = world_base[:3, :3].T
        jac[k, :3], jac[k, 3:] = rot_t @ full[:3, cols], rot_t @ full[3:, cols]
    return pose, jac


def dls_numpy(jac: np.ndarray, lam: float) -> np.ndarray:
    """Jᵀ(JJᵀ + λ²I)⁻¹, batched."""
    gram = jac @ jac.transpose(0, 2, 1) + lam**2 * np.eye(jac.shape[1])
    return jac.transpose(0, 2, 1) @ np.linalg.inv(gram)


def assert_pinv_close(actual, expected, jac, lam, rtol):
    """J† equal up to ``rtol`` times the conditioning of JJᵀ + λ²I (how far an equally small change of J
    moves J†) times max|J†|, configuration by configuration."""
    sigma = np.linalg.svd(jac, compute_uv=False)
    kappa = (sigma[:, 0] ** 2 + lam**2) / (sigma[:, -1] ** 2 + lam**2)
    error = np.abs(actual - expected).max(axis=(1, 2))
    bound = rtol * kappa * np.abs(expected).max(axis=(1, 2))
    assert np.all(error <= bound), float((error / bound).max())


def random_q(robot, n, seed):
    return np.random.default_rng(seed).uniform(robot.lower, robot.upper, (n, robot.dof))


CASES = {
    "planar3r": (lambda: Path(shipped("planar3r")).read_text(), "base_link", "tool", None),
    "titan2": (lambda: Path(shipped("titan2")).read_text(), "base_link", "tool", None),
    "wam7": (lambda: Path(shipped("wam7")).read_text(), "base_link", "tool", None),
    "rpr_arm": (lambda: PRISMATIC_ARM, "base", "flange", None),
    "branched6": (lambda: BRANCHED_ARM, "mount", "tcp", {"rail_turn": 0.7}),
}


def chain_names(robot_text: str, base: str, tip: str) -> list[str]:
    """The moving joints from base to tip, read with pinocchio's parser (its parent links)."""
    model = pin.buildModelFromXML(robot_text)
    frame = model.frames[model.getFrameId(tip, pin.BODY)]
    stop = model.frames[model.getFrameId(base, pin.BODY)].parentJoint
    out, joint = [], frame.parentJoint
    while joint != stop:
        out.append(model.names[joint])
        joint = model.parents[joint]
    return out[::-1]


@pytest.mark.parametrize("case", sorted(CASES))
def test_pose_jacobian_and_dls_match_pinocchio(case, tmp_path):
    text, base, tip, other = CASES[case][0](), *CASES[case][1:]
    path = tmp_path / f"{case}.urdf"
    path.write_text(text)
    robot = load_robot(path, base=base if case == "branched6" else None, tip=tip if case == "branched6" else None)
    chain = chain_names(text, base, tip)
    assert robot.dof == len(chain)
    q = np.concatenate([random_q(robot, 300, seed=1), robot.as_batch(robot.home)])
    pose, jac = oracle(text, base, tip, chain, q, other)
    for batch in (q, q[:3]):                   # the vectorised and the per-configuration path
        got_pose, got_jac, got_pinv = robot.fk_jacobian_dls(batch, LAMBDA)
        n = len(batch)
        np.testing.assert_allclose(got_pose, pose[:n], atol=1e-9, rtol=0)
        np.testing.assert_allclose(got_jac, jac[:n], atol=1e-9, rtol=0)
        np.testing.assert_allclose(got_pinv, dls_numpy(jac[:n], LAMBDA), atol=1e-9, rtol=0)
    np.testing.assert_allclose(robot.frames(q)[:, -1], pose, atol=1e-9, rtol=0)


def test_the_chain_converts_exactly_into_dh_with_base_and_tool():
    """The branched arm needs both transforms (its first axis is tilted, its flange rotated); the
    shipped URDFs, built the DH way, need neither."""
    robot = load_robot_text(BRANCHED_ARM, base="mount", tip="tcp")
    assert not np.allclose(robot.base, np.eye(4)) and not np.allclose(robot.tool, np.eye(4))
    np.testing.assert_allclose(robot.base[:3, 2], [0.0, 0.6, 0.8], atol=1e-15)   # frame 0's z: axis 1
    for name in ("planar3r", "titan2", "wam7"):
        urdf = load_robot(shipped(name))
        np.testing.assert_array_equal(urdf.base, np.eye(4))
        np.testing.assert_array_equal(urdf.tool, np.eye(4))


def load_robot_text(text: str, **options) -> Robot:
    """``load_robot`` of a URDF given as text."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "arm.urdf"
        path.write_text(text)
        return load_robot(path, **options)


@pytest.mark.parametrize("name", ["planar3r", "titan2", "wam7"])
def test_shipped_urdfs_equal_their_dh_files(name):
    dh = load_robot(name)
    urdf = load_robot(shipped(name), task=list(dh.task), length_unit=dh.length_unit)
    np.testing.assert_allclose(urdf.lower, dh.lower, atol=1e-15, rtol=0)
    np.testing.assert_allclose(urdf.upper, dh.upper, atol=1e-15, rtol=0)
    np.testing.assert_array_equal(urdf.continuous, dh.continuous)
    q = random_q(dh, 2000, seed=2)
    for batch in (q, q[:4]):
        expected = dh.fk_jacobian_dls(batch, LAMBDA)
        got = urdf.fk_jacobian_dls(batch, LAMBDA)
        np.testing.assert_allclose(got[0], expected[0], atol=1e-12, rtol=0)
        np.testing.assert_allclose(got[1], expected[1], atol=1e-12, rtol=0)
        assert_pinv_close(got[2], expected[2], expected[1], LAMBDA, 1e-12)


@pytest.mark.parametrize("name", ["planar3r", "titan2", "wam7"])
def test_shipped_urdfs_are_what_the_generator_writes(name):
    dh = load_robot(name)
    assert (ROBOTS / f"{name}.urdf").read_text() == robot_to_urdf(dh, LENGTH_UNITS[dh.length_unit])


def test_a_urdf_robot_is_rebuilt_from_its_source_text_with_the_same_hash():
    robot = load_robot_text(PRISMATIC_ARM, task=["x", "y", "z"])
    again = Robot.from_yaml_text(robot.source_text)
    assert again.kinematics_hash == robot.kinematics_hash
    assert robot.task == ("x", "y", "z") and robot.name == "rpr_arm"
    q = random_q(robot, 50, seed=3)
    np.testing.assert_array_equal(again.fk(q), robot.fk(q))
    other = load_robot_text(PRISMATIC_ARM.replace('xyz="0.04 0.01 -0.02"', 'xyz="0.04 0.01 -0.03"'), task=["x", "y", "z"])
    assert other.kinematics_hash != robot.kinematics_hash     # the tool enters the hash


def test_continuous_joints_get_pi_limits_and_a_home_inside_the_limits():
    robot = load_robot_text(PRISMATIC_ARM)
    assert robot.continuous.tolist() == [False, False, False, True]
    assert robot.lower[3] == -math.pi and robot.upper[3] == math.pi
    assert robot.home[1] == pytest.approx(0.25)        # the slide's zero is outside [0.05, 0.45]
    assert np.all((robot.lower <= robot.home) & (robot.home <= robot.upper))


BAD = {
    "malformed": (PRISMATIC_ARM.replace("</robot>", ""), {}, "not well-formed XML"),
    "unknown base": (PRISMATIC_ARM, {"base": "nope"}, "unknown link 'nope' given as the base"),
    "unknown tip": (PRISMATIC_ARM, {"tip": "nope"}, "unknown link 'nope' given as the tip"),
    "no chain": (BRANCHED_ARM, {"base": "camera", "tip": "tcp"}, "no chain from base link 'camera' down to tip"),
    "two leaves": (BRANCHED_ARM, {}, "2 tip candidates .* choose the tip link"),
    "floating": (PRISMATIC_ARM.replace('name="slide" type="prismatic"', 'name="slide" type="floating"'), {},
                 "'slide' is a floating joint"),
    "planar": (PRISMATIC_ARM.replace('name="wrist" type="revolute"', 'name="wrist" type="planar"'), {},
               "'wrist' is a planar joint"),
    "mimic": (PRISMATIC_ARM.replace('<axis xyz="1 0 0"/>\n    <limit', '<axis xyz="1 0 0"/><mimic joint="turn"/>\n    <limit'),
              {}, "'wrist' mimics another joint"),
    "unknown link in a joint": (PRISMATIC_ARM.replace('<child link="l2"/>', '<child link="l9"/>'), {},
                                "names link 'l9', which is not a <link>"),
    "no limits": (PRISMATIC_ARM.replace('<limit lower="-1.8" upper="1.2" effort="10" velocity="1"/>', ''), {},
                  "'wrist' needs <limit lower"),
    "bad number": (PRISMATIC_ARM.replace('xyz="0 0.6 0.8"', 'xyz="0 0.6"'), {}, "must be 3 finite numbers"),
    "not a robot": ("<link name='a'/>", {}, "root element is <link>"),
    "bad task": (PRISMATIC_ARM, {"task": ["x", "q"]}, "task row 'q' is not one of"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_urdfs_are_refused_with_what_to_do(case):
    text, options, message = BAD[case]
    with pytest.raises(IkpipeError, match=message):
        load_robot_text(text, **options)


def test_a_mimic_joint_off_the_chain_is_ignored():
    text = BRANCHED_ARM.replace('<joint name="camera_fix" type="fixed">',
                                '<joint name="camera_fix" type="revolute"><mimic joint="j1"/>'
                                '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>')
    assert load_robot_text(text, base="mount", tip="tcp").dof == 6


def test_urdf_options_on_a_yaml_robot_and_missing_files_are_refused(tmp_path):
    with pytest.raises(IkpipeError, match="apply to URDF files"):
        load_robot("wam7", tip="tool")
    with pytest.raises(IkpipeError, match="apply to URDF files"):
        load_robot("wam7", name="master")
    with pytest.raises(IkpipeError, match="'name' must be a name such as planar3r"):
        load_robot(shipped("wam7"), tip="tool", name="my arm")
    with pytest.raises(IkpipeError, match="does not exist"):
        load_robot(tmp_path / "missing.urdf")


NEARLY_PARALLEL = """<?xml version="1.0"?>
<robot name="rounded">
  <link name="b"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="t"/>
  <joint name="j1" type="revolute"><parent link="b"/><child link="l1"/>
    <origin xyz="0 0 0.2" rpy="1.5708 0 0"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.4 0 0" rpy="0 TILT 0"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.3 0 0" rpy="-1.5708 0 0"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="tf" type="fixed"><parent link="l3"/><child link="t"/><origin xyz="0.1 0 0.05"/></joint>
</robot>
"""
"""Axes 1 and 2 parallel but for a tilt of TILT rad towards each other (their common normal ~0.4/TILT m
away), rounded π/2 origins (1.5708)."""


def test_nearly_parallel_axes_are_made_parallel_within_their_rounding():
    text = NEARLY_PARALLEL.replace("TILT", "0.000003")
    robot = load_robot_text(text, task=["x", "y", "z"])
    q = random_q(robot, 100, seed=4)
    pose, jac = oracle(text, "b", "t", ["j1", "j2", "j3"], q)
    error = max(np.abs(robot.fk(q) - pose).max(), np.abs(robot.jacobian(q, full=True) - jac).max())
    # turning about an axis tilted by ε moves a frame by at most 2ε (rad, and m per m of reach < 1 m)
    assert 1e-9 < error <= 2 * 3e-6
    exact = load_robot_text(NEARLY_PARALLEL.replace("TILT", "0"), task=["x", "y", "z"])
    pose, jac = oracle(NEARLY_PARALLEL.replace("TILT", "0"), "b", "t", ["j1", "j2", "j3"], q)
    assert np.abs(exact.fk(q) - pose).max() <= 1e-12 and np.abs(exact.jacobian(q, full=True) - jac).max() <= 1e-12


def test_axes_clearly_but_slightly_off_parallel_are_refused():
    with pytest.raises(IkpipeError, match="'j1': its axis and the next are nearly but not exactly parallel"):
        load_robot_text(NEARLY_PARALLEL.replace("TILT", "0.0001"))
    assert load_robot_text(NEARLY_PARALLEL.replace("TILT", "0.1")).dof == 3    # a clear angle: exact DH


@pytest.mark.parametrize("text, tip", [(PRISMATIC_ARM, None), (BRANCHED_ARM, "tcp")])
def test_a_urdf_configuration_gets_the_same_bits_alone_as_in_a_batch(text, tip):
    """With base and tool transforms too, the per-configuration path repeats the vectorised one."""
    robot = load_robot_text(text, **({"tip": tip} if tip else {}))
    q = random_q(robot, 40, seed=8)
    batch = robot.fk_jacobian_dls(q, 0.05)
    for k in range(len(q)):
        for alone, together in zip(robot.fk_jacobian_dls(q[k], 0.05), batch):
            assert alone[0].tobytes() == together[k].tobytes()


# -- the command line --------------------------------------------------------------------------------

def cli(*args):
    from typer.testing import CliRunner

    from ikpipe.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


def test_sample_reads_a_urdf_chain_and_robot_writes_it_as_yaml(tmp_path, monkeypatch):
    import h5py

    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")

    arm = tmp_path / "arm.urdf"
    arm.write_text(BRANCHED_ARM)
    result = cli("sample", arm, "--tip", "tcp", "--task", "x,y,z", "--n", 300, "--out", tmp_path / "d.h5")
    assert result.exit_code == 0, result.output
    expected = load_robot(arm, tip="tcp", task=["x", "y", "z"])
    with h5py.File(tmp_path / "d.h5") as f:
        assert f.attrs["kinematics_hash"] == expected.kinematics_hash
        q, pinv = f["train/q"][()], f["train/pinv"][()]
    np.testing.assert_array_equal(pinv, expected.dls(q, 0.01))
    result = cli("robot", arm, "--tip", "tcp", "--task", "x,y,z", "--out", tmp_path / "arm.yaml")
    assert result.exit_code == 0, result.output
    assert load_robot(tmp_path / "arm.yaml").kinematics_hash == expected.kinematics_hash
    for robot, options in ((arm, ["--tip", "tcp", "--task", "x,y,z"]), (tmp_path / "arm.yaml", [])):
        result = cli("train", robot, "grnn", *options, "--data", tmp_path / "d.h5", "--out", tmp_path / "g",
                     "--set", "spread=0.3", "--set", "base_rotation=false")
        assert result.exit_code == 0, result.output
    result = cli("train", arm, "grnn", "--tip", "camera", "--data", tmp_path / "d.h5", "--out", tmp_path / "c")
    assert result.exit_code == 2 and "was sampled for a different branched6" in " ".join(result.output.split())


@pytest.mark.parametrize("args, needle", [
    (["--tip", "nowhere"], "unknown link 'nowhere' given as the tip"),
    ([], "has 2 tip candidates ('tcp', 'camera'); choose the tip link"),
    (["--tip", "tcp", "--task", "x,q"], "task row 'q' is not one of"),
])
def test_bad_urdf_options_exit_2_with_one_line(tmp_path, args, needle):
    arm = tmp_path / "arm.urdf"
    arm.write_text(BRANCHED_ARM)
    result = cli("sample", arm, *args, "--n", 100, "--out", tmp_path / "d.h5")
    assert result.exit_code == 2
    assert needle in " ".join(result.output.split()) and "Traceback" not in result.output
    assert not (tmp_path / "d.h5").exists()


def test_urdf_options_on_a_bundled_robot_and_writing_over_the_robot_file_are_refused(tmp_path):
    result = cli("sample", "titan2", "--tip", "tool", "--n", 100, "--out", tmp_path / "d.h5")
    assert result.exit_code == 2 and "apply to URDF files (.urdf) only" in " ".join(result.output.split())
    arm = tmp_path / "arm.yaml"
    assert cli("robot", shipped("planar3r"), "--out", arm).exit_code == 0
    before = arm.read_text()
    result = cli("robot", arm, "--out", arm)
    assert result.exit_code == 2 and "robot file" in result.output
    assert arm.read_text() == before


WITH_BASE_AND_TOOL = """
name: mounted
length_unit: m
task: [x, y, z, wx, wy, wz]
base: {xyz: [0.2, -0.1, 0.4], rpy_deg: [30, -20, 75]}
tool: {xyz: [0.05, 0.02, 0.12], rpy_deg: [10, 5, -40]}
joints:
  - {type: revolute, a: 0.1, alpha_deg: 90, d: 0.3, min_deg: -170, max_deg: 170}
  - {type: prismatic, a: 0.05, alpha_deg: -90, theta_deg: 90, offset: 0.2, min: 0.0, max: 0.5}
  - {type: revolute, a: 0.2, alpha_deg: 30, d: 0.1, offset_deg: 10, min_deg: -170, max_deg: 170}
  - {type: revolute, a: 0.0, alpha_deg: 90, d: 0.0, min_deg: -170, max_deg: 170}
  - {type: revolute, a: 0.0, alpha_deg: -90, d: 0.15, min_deg: -170, max_deg: 170}
  - {type: revolute, a: 0.0, alpha_deg: 0, d: 0.08, min_deg: -170, max_deg: 170}
"""


def test_the_c_dls_export_of_a_chain_with_base_and_tool_transforms_verifies(tmp_path):
    """A base rotation turns J's rows and a tool offset moves the point the Jacobian is taken at:
    the C export must apply both (verified against Robot.dls)."""
    from ikpipe.export import export_dls

    robot = Robot.from_yaml_text(WITH_BASE_AND_TOOL)
    plain = Robot.from_yaml_text("\n".join(line for line in WITH_BASE_AND_TOOL.splitlines()
                                           if not line.startswith(("base:", "tool:"))))
    q = random_q(robot, 5, seed=3)
    assert np.abs(robot.dls(q, 0.05) - plain.dls(q, 0.05)).max() > 0.1     # the transforms matter
    report = export_dls(robot, 0.05, tmp_path, n_verify=1000)
    worst = max(c["max_relative_error"] for c in report["checks"] if "status" not in c["what"])
    assert worst <= 1e-9 and (tmp_path / "c" / "ikpipe.c").exists()


def test_base_rotation_is_refused_for_a_tilted_base_and_holds_for_a_base_turned_about_z():
    from ikpipe.models import get_family
    from ikpipe.models.preprocessing import apply_base_rotation

    tilted = Robot.from_yaml_text(WITH_BASE_AND_TOOL)
    with pytest.raises(IkpipeError, match=r"needs joint 1 to turn about the base z axis, but its axis is"):
        get_family("grnn")(base_rotation=True).check_hyper(robot=tilted)
    turned = Robot.from_yaml_text(WITH_BASE_AND_TOOL.replace("rpy_deg: [30, -20, 75]", "rpy_deg: [0, 0, 75]"))
    get_family("grnn")(base_rotation=True).check_hyper(robot=turned)
    q = random_q(turned, 20, seed=4)
    at_zero = turned.dls(np.column_stack([np.zeros(20), q[:, 1:]]), 0.05).reshape(20, -1)
    np.testing.assert_allclose(apply_base_rotation(at_zero, q, tuple(turned.task), sign=1),
                               turned.dls(q, 0.05).reshape(20, -1), rtol=0, atol=1e-12)


def test_a_urdf_robot_declared_in_params_runs_through_dvc(tmp_path):
    """params.yaml's urdf_robots + sample entry: `dvc repro` writes the robot file and samples it (in a git
    copy of the project), pinocchio's pose of the URDF agrees with the dataset's, and editing the URDF
    makes the robot's stages stale."""
    import shutil
    import subprocess

    import h5py
    import yaml

    project = tmp_path / "project"
    shutil.copytree(REPO / "ikpipe", project / "ikpipe", ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("dvc.yaml", "params.yaml"):
        shutil.copy(REPO / name, project / name)
    (project / "robots").mkdir()
    (project / "robots" / "rpr.urdf").write_text(PRISMATIC_ARM)
    params = yaml.safe_load((project / "params.yaml").read_text())
    params["urdf_robots"] = {"rpr": {"urdf": "robots/rpr.urdf", "base": "base", "tip": "flange",
                                     "task": "x,y,z", "length_unit": "m"}}
    params["sample"]["rpr"] = {"n": 300, "seed": 0, "damping": 0.01, "sampler": "uniform", "split": "0.7,0.15,0.15"}
    (project / "params.yaml").write_text(yaml.safe_dump(params))

    def run(*args):
        done = subprocess.run(args, cwd=project, capture_output=True, text=True, timeout=300,
                              env={**os.environ, "PYTHONPATH": str(project)})
        assert done.returncode == 0, done.stdout + done.stderr
        return done.stdout

    run("git", "init", "-q")
    run("dvc", "init", "-q")
    run("dvc", "repro", "sample@rpr")
    robot = load_robot(project / "ikpipe" / "robots" / "rpr.yaml")
    assert robot.name == "rpr" and list(robot.task) == ["x", "y", "z"]
    with h5py.File(project / "data" / "rpr" / "dataset.h5") as f:
        assert f.attrs["robot"] == "rpr" and f.attrs["kinematics_hash"] == robot.kinematics_hash
        q, stored = f["train/q"][:20], f["train/pose"][:20]
    chain = chain_names(PRISMATIC_ARM, "base", "flange")
    pose, _ = oracle(PRISMATIC_ARM, "base", "flange", chain, q)
    np.testing.assert_allclose(stored, pose, atol=1e-9)
    assert "up to date" in run("dvc", "status", "robot@rpr", "sample@rpr").lower()
    (project / "robots" / "rpr.urdf").write_text(PRISMATIC_ARM.replace('xyz="0.07 0 0"', 'xyz="0.09 0 0"'))
    status = run("dvc", "status", "robot@rpr", "sample@rpr")
    assert "robot@rpr" in status and "robots/rpr.urdf" in status


def test_a_urdf_is_told_by_its_suffix_in_any_case(tmp_path):
    shouting = tmp_path / "ARM.URDF"
    shouting.write_text((REPO / "tests" / "robots" / "ur5_robot.urdf").read_text(encoding="utf-8"), encoding="utf-8")
    robot = load_robot(shouting, tip="tool0")
    model = pin.buildModelFromUrdf(str(shouting))
    assert robot.dof == model.nq == 6
    q = random_q(robot, 5, seed=1)
    data = model.createData()
    for row in range(len(q)):
        pin.framesForwardKinematics(model, data, q[row])
        np.testing.assert_allclose(robot.fk(q[row:row + 1])[0][:3, 3], data.oMf[model.getFrameId("tool0")].translation,
                                   atol=1e-9)
