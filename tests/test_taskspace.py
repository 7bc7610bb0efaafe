"""Task-space working regions (``method: task``, ikpipe/taskspace.py): the generated configurations
lie in the region (pinocchio's poses of a public URDF arm), on the reference's solution branch (an
independent continuation back to the reference, against rejection samples of the whole joint box as
the oracle), and a redundant arm's self-motion stays within its declared bound around an independent
minimum-norm motion."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ikpipe import dataset as ds
from ikpipe import taskspace
from ikpipe.errors import IkpipeError
from ikpipe.kinematics import load_robot
from ikpipe.region import region_from_spec

pin = pytest.importorskip("pinocchio")

UR5 = Path(__file__).parent / "robots" / "ur5_robot.urdf"
"""Universal Robots' UR5 from example-robot-data (licence beside it): five joints turn ±360°."""
UR5_TASK = ["x", "y", "z", "wx", "wy", "wz"]
UR5_REFERENCE = [0, -60, 90, -120, -90, 0]
UR5_SPEC = {"reference_deg": UR5_REFERENCE, "radius": 0.14, "cone_deg": 25.0}   # 15 % of its reach
TITAN_SPEC = {"reference_deg": [0, 60, -110, 30, 0, 0], "radius": 12.0, "cone_deg": 25.0}


def ur5():
    return load_robot(UR5, base="base_link", tip="tool0", task=UR5_TASK)


def pinocchio_poses(q: np.ndarray) -> np.ndarray:
    """tool0 in base_link coordinates ``(N, 4, 4)`` by pinocchio's own URDF parser."""
    model = pin.buildModelFromXML(UR5.read_text())
    data = model.createData()
    base, tip = model.getFrameId("base_link", pin.BODY), model.getFrameId("tool0", pin.BODY)
    out = np.empty((len(q), 4, 4))
    for k, row in enumerate(q):
        pin.framesForwardKinematics(model, data, row)
        out[k] = np.linalg.inv(data.oMf[base].homogeneous) @ data.oMf[tip].homogeneous
    return out


def continue_to(robot, q: np.ndarray, pose_goal: np.ndarray, steps: int = 64, polish: int = 12) -> np.ndarray:
    """An independent solver: from q ``(N, dof)`` along the straight task-space line to the pose
    ``pose_goal (N, 4, 4)`` (position linearly, rotation by the slerp of scipy), one Newton step with
    numpy's SVD pseudo-inverse of the full 6-row Jacobian per waypoint, then ``polish`` iterations.
    For a redundant arm this is the minimum-norm motion."""
    start = robot.fk(q)
    rot0 = Rotation.from_matrix(start[:, :3, :3])
    delta = (Rotation.from_matrix(pose_goal[:, :3, :3]) * rot0.inv()).as_rotvec()
    for s in [*np.linspace(0, 1, steps + 1)[1:], *([1.0] * polish)]:
        p_goal = start[:, :3, 3] + s * (pose_goal[:, :3, 3] - start[:, :3, 3])
        r_goal = (Rotation.from_rotvec(s * delta) * rot0).as_matrix()
        pose = robot.fk(q)
        err = np.concatenate([p_goal - pose[:, :3, 3],
                              Rotation.from_matrix(r_goal @ pose[:, :3, :3].transpose(0, 2, 1)).as_rotvec()], axis=1)
        q = q + np.einsum("nij,nj->ni", np.linalg.pinv(robot.jacobian(q, full=True)), err)
    return q


def test_ur5_samples_with_360_degree_joints_lie_in_the_region_by_pinocchio(tmp_path):
    robot = ur5()
    assert np.all(robot.upper - robot.lower >= 2 * math.pi)   # no joint box picks a branch here
    region = region_from_spec(robot, UR5_SPEC)
    path = ds.sample(robot, tmp_path / "ur5.h5", n=1500, region=region, seed=3)
    attrs = ds.read_attrs(path)
    assert attrs["region_acceptance"] > 0.9, attrs
    q = np.concatenate([ds.read_split(path, split)["q"] for split in ds.SPLITS])
    assert len(q) == 1500
    pose, ref = pinocchio_poses(q), pinocchio_poses(np.radians([UR5_REFERENCE]))[0]
    offset = np.linalg.norm(pose[:, :3, 3] - ref[:3, 3], axis=1)
    tilt = np.degrees(np.arccos(np.clip(pose[:, :3, 2] @ ref[:3, 2], -1, 1)))
    assert offset.max() <= 0.14 + 1e-9 and tilt.max() <= 25.0 + 1e-9
    # the samples fill the region rather than a shell or a point: uniform in the ball, median ≈ 0.79 R
    assert 0.7 * 0.14 < np.median(offset) < 0.87 * 0.14


@pytest.mark.parametrize("name", ["titan2", "ur5"])
def test_samples_are_on_the_reference_branch_and_cover_the_oracle_s(name):
    """Every generated sample connects back to the reference (an independent continuation ends there)
    and has the reference's sign of det J; rejection samples of the same targets over the whole joint
    box (the TCP in the ball, the whole orientation within the cone), the oracle, hold other branches
    too, and those on the reference's branch lie within the generated samples' joint ranges."""
    robot = ur5() if name == "ur5" else load_robot("titan2")
    spec = UR5_SPEC if name == "ur5" else TITAN_SPEC
    region = region_from_spec(robot, spec)
    made = taskspace.generate(robot, region, np.random.default_rng(1).random((300, taskspace.draw_width(robot))))
    q = made.q
    assert len(q) >= 280
    ref = np.repeat(region.reference_q[None, :], len(q), axis=0)
    back = continue_to(robot, q, robot.fk(ref))
    assert np.abs(back - ref).max() < 1e-6
    sign_ref = np.sign(np.linalg.det(robot.jacobian(region.reference_q, full=True)))[0]
    assert np.all(np.sign(np.linalg.det(robot.jacobian(q, full=True))) == sign_ref)

    rng = np.random.default_rng(2)
    oracle = []
    while sum(len(o) for o in oracle) < 150:
        draws = rng.uniform(robot.lower, robot.upper, (200_000, robot.dof))
        inside = region.status(robot, draws) == 0
        # the generator's orientations: the whole rotation within the cone (roll included)
        turn = Rotation.from_matrix(robot.fk(draws[inside])[:, :3, :3] @ robot.fk(region.reference_q)[0, :3, :3].T)
        oracle.append(draws[inside][turn.magnitude() <= region.cone])
    oracle = np.concatenate(oracle)
    same = np.sign(np.linalg.det(robot.jacobian(oracle, full=True))) == sign_ref
    ref_oracle = np.repeat(region.reference_q[None, :], len(oracle), axis=0)
    # connected without a 2π wrap: a joint wound a turn further is not where tracking from the reference goes
    connected = same & (np.abs(continue_to(robot, oracle, robot.fk(ref_oracle)) - ref_oracle).max(axis=1) < 1e-6)
    assert 0 < connected.mean() < 1           # the box holds the reference's branch and others
    on_branch = oracle[connected]
    slack = math.radians(3.0)
    low, high = q.min(axis=0) - slack, q.max(axis=0) + slack
    inside = (on_branch >= low) & (on_branch <= high)
    assert inside.mean() > 0.98, on_branch[~inside.all(axis=1)]


def test_the_self_motion_stays_within_its_bound_around_the_minimum_norm_motion():
    robot = load_robot("wam7")
    u = np.random.default_rng(4).random((200, taskspace.draw_width(robot)))
    spread = {}
    for bound in (0.0, 20.0):
        region = region_from_spec(robot, {"radius": 0.3, "cone_deg": 25.0, "self_motion_deg": bound, "jitter_deg": 0})
        q = taskspace.generate(robot, region, u).q
        ref = np.repeat(region.reference_q[None, :], len(q), axis=0)
        minimum_norm = continue_to(robot, ref, robot.fk(q), steps=256)
        spread[bound] = np.degrees(np.linalg.norm(q - minimum_norm, axis=1))
    # min-norm only: within the two discretisations' difference of the same continuous motion
    assert spread[0.0].max() < 2.5
    assert spread[20.0].max() <= 20.0 + 2.5
    assert np.percentile(spread[20.0], 90) > 12.0        # the bound is used, not vacuous


def test_a_singular_reference_is_refused(tmp_path):
    robot = ur5()   # all joints 0: the arm stretched out, the elbow singular
    region = region_from_spec(robot, {"reference_deg": [0] * 6, "radius": 0.1, "cone_deg": 20})
    with pytest.raises(IkpipeError, match=r"reference configuration is singular \(sigma_min"):
        ds.sample(robot, tmp_path / "s.h5", n=100, region=region)
    assert not (tmp_path / "s.h5").exists()


def test_a_task_region_refuses_the_sobol_sampler(tmp_path):
    robot = load_robot("titan2")
    with pytest.raises(IkpipeError, match="sampler 'sobol'.*method: rejection"):
        ds.sample(robot, tmp_path / "s.h5", n=100, sampler="sobol", region=region_from_spec(robot, TITAN_SPEC))
