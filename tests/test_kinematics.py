"""Kinematics claims of thesis chapter 2, checked against independent computations."""

import numpy as np
import pytest

from ikpipe.errors import IkpipeError
from ikpipe.kinematics import Robot, dls, load_robot, pcr, pinv_svd, singular_values

PRISMATIC_YAML = """
name: rpr
description: revolute-prismatic-revolute test arm
length_unit: m
task: [x, y, z, wx, wy, wz]
joints:
  - {type: revolute, a: 0.1, alpha_deg: 90, d: 0.3, min_deg: -170, max_deg: 170}
  - {type: prismatic, a: 0.05, alpha_deg: -90, theta_deg: 90, offset: 0.2, min: 0.0, max: 0.5}
  - {type: revolute, a: 0.2, alpha_deg: 30, d: 0.1, offset_deg: 10, min_deg: -170, max_deg: 170}
"""


def robots():
    return [load_robot("planar3r"), load_robot("titan2"), load_robot("wam7"),
            Robot.from_yaml_text(PRISMATIC_YAML)]


def random_q(robot, n, seed=0):
    return np.random.default_rng(seed).uniform(robot.lower, robot.upper, (n, robot.dof))


def finite_difference_jacobian(robot, q, h=1e-6):
    """Central differences of FK: linear rows from the position, angular rows from
    the skew part of dR/dq · Rᵀ (eq. 2.5)."""
    rot = robot.fk(q)[:, :3, :3]
    jac = np.empty((len(q), 6, robot.dof))
    for i in range(robot.dof):
        step = np.zeros(robot.dof)
        step[i] = h
        plus, minus = robot.fk(q + step), robot.fk(q - step)
        jac[:, :3, i] = (plus[:, :3, 3] - minus[:, :3, 3]) / (2 * h)
        omega = (plus[:, :3, :3] - minus[:, :3, :3]) / (2 * h) @ rot.transpose(0, 2, 1)
        jac[:, 3:, i] = np.stack([omega[:, 2, 1], omega[:, 0, 2], omega[:, 1, 0]], axis=1)
    return jac


@pytest.mark.parametrize("robot", robots(), ids=lambda r: r.name)
def test_geometric_jacobian_matches_finite_differences_of_fk(robot):
    q = random_q(robot, 200, seed=1)
    assert np.abs(robot.jacobian(q, full=True) - finite_difference_jacobian(robot, q)).max() <= 1e-6


@pytest.mark.parametrize("robot", robots(), ids=lambda r: r.name)
def test_fk_is_a_rigid_transform_and_equals_the_last_frame(robot):
    q = random_q(robot, 100, seed=2)
    pose, frames = robot.fk(q), robot.frames(q)
    assert frames.shape == (100, robot.dof + 1, 4, 4)
    np.testing.assert_array_equal(frames[:, -1], pose)
    np.testing.assert_allclose(frames[:, 0], np.broadcast_to(np.eye(4), (100, 4, 4)), atol=0)
    rot = pose[:, :3, :3]
    np.testing.assert_allclose(rot @ rot.transpose(0, 2, 1), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)


def test_planar_fk_and_jacobian_match_the_closed_forms_of_eqs_5_1_and_5_3():
    robot = load_robot("planar3r")
    q = random_q(robot, 500, seed=3)
    t1, t12, t123 = q[:, 0], q[:, 0] + q[:, 1], q.sum(axis=1)
    pose = robot.fk(q)
    np.testing.assert_allclose(pose[:, 0, 3], np.cos(t1) + np.cos(t12) + np.cos(t123), atol=1e-14)
    np.testing.assert_allclose(pose[:, 1, 3], np.sin(t1) + np.sin(t12) + np.sin(t123), atol=1e-14)
    np.testing.assert_allclose(pose[:, 0, 0], np.cos(t123), atol=1e-15)
    expected = np.stack([
        np.stack([-np.sin(t1) - np.sin(t12) - np.sin(t123), -np.sin(t12) - np.sin(t123), -np.sin(t123)], 1),
        np.stack([np.cos(t1) + np.cos(t12) + np.cos(t123), np.cos(t12) + np.cos(t123), np.cos(t123)], 1),
    ], axis=1)
    np.testing.assert_allclose(robot.jacobian(q), expected, atol=1e-14)


def test_titan_first_frame_matches_eq_3_3():
    robot = load_robot("titan2")
    q = random_q(robot, 20, seed=4)
    c, s = np.cos(q[:, 0]), np.sin(q[:, 0])
    zero, one = np.zeros_like(c), np.ones_like(c)
    expected = np.stack([
        np.stack([c, zero, s, 4.77 * c], 1), np.stack([s, zero, -c, 4.77 * s], 1),
        np.stack([zero, one, zero, 7.67 * one], 1), np.stack([zero, zero, zero, one], 1)], axis=1)
    np.testing.assert_allclose(robot.frames(q)[:, 1], expected, atol=1e-14)


@pytest.mark.parametrize("robot", robots(), ids=lambda r: r.name)
def test_dls_label_satisfies_the_normal_equations(robot):
    """(JᵀJ + λ²I) J† = Jᵀ (eq. 2.23), relative to the size of the terms involved."""
    q, lam = random_q(robot, 2000, seed=5), 0.05
    jac = robot.jacobian(q)
    pinv = robot.dls(q, lam)
    lhs_matrix = jac.transpose(0, 2, 1) @ jac + lam**2 * np.eye(robot.dof)
    residual = np.abs(lhs_matrix @ pinv - jac.transpose(0, 2, 1)).max(axis=(1, 2))
    scale = np.linalg.norm(lhs_matrix, 2, axis=(1, 2)) * np.linalg.norm(pinv, 2, axis=(1, 2))
    assert (residual / scale).max() <= 1e-10
    if robot.name in ("planar3r", "wam7"):  # unit-size entries: the absolute bound holds too
        assert residual.max() <= 1e-10


@pytest.mark.parametrize("robot", robots(), ids=lambda r: r.name)
def test_dls_with_zero_damping_equals_the_svd_pseudo_inverse_away_from_singularities(robot):
    q = random_q(robot, 2000, seed=6)
    jac = robot.jacobian(q)
    sigma = singular_values(jac)
    regular = sigma[:, -1] / sigma[:, 0] > 1e-2
    assert regular.sum() > 100
    exact = np.linalg.pinv(jac[regular])
    np.testing.assert_allclose(dls(jac[regular], 0.0), exact, atol=1e-10, rtol=0)
    np.testing.assert_allclose(pinv_svd(jac[regular]), exact, atol=1e-10, rtol=0)


def test_dls_equals_the_filter_factor_form_of_eq_2_25():
    robot = load_robot("wam7")
    jac = robot.jacobian(random_q(robot, 300, seed=7))
    lam = 0.1
    u, s, vt = np.linalg.svd(jac, full_matrices=False)
    expected = np.einsum("nia,ni,nbi->nab", vt, s / (s**2 + lam**2), u)
    np.testing.assert_allclose(dls(jac, lam), expected, atol=1e-12)


def test_dls_for_an_arm_with_fewer_joints_than_task_rows_uses_the_left_form():
    robot = Robot.from_yaml_text(PRISMATIC_YAML)  # 3 joints, 6 task rows
    jac = robot.jacobian(random_q(robot, 200, seed=8))
    lam = 0.02
    expected = np.linalg.solve(jac.transpose(0, 2, 1) @ jac + lam**2 * np.eye(3), jac.transpose(0, 2, 1))
    np.testing.assert_allclose(dls(jac, lam), expected, atol=1e-10)


def test_zero_damping_at_a_singularity_is_a_user_error():
    robot = load_robot("planar3r")
    stretched = np.zeros((1, 3))  # all links aligned: rank 1 in x, y
    with pytest.raises(IkpipeError, match="singular"):
        robot.dls(stretched, 0.0)
    assert np.isfinite(robot.dls(stretched, 0.01)).all()


def test_pcr_drops_singular_values_above_the_condition_threshold():
    rng = np.random.default_rng(9)
    u, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    v, _ = np.linalg.qr(rng.normal(size=(7, 7)))
    s = np.array([10.0, 5.0, 2.0, 1.0, 0.5, 1e-4])
    jac = (u @ np.diag(s) @ v[:6])[None]
    kept = np.einsum("ia,i,bi->ab", v[:5], 1 / s[:5], u[:, :5])
    np.testing.assert_allclose(pcr(jac, max_condition=1e3)[0], kept, atol=1e-12)
    np.testing.assert_allclose(pcr(jac, max_condition=1e6)[0], np.linalg.pinv(jac[0]), atol=1e-9)


def test_single_configuration_and_bad_shapes():
    robot = load_robot("titan2")
    assert robot.fk(robot.home).shape == (1, 4, 4)
    with pytest.raises(IkpipeError, match=r"shape \(N, 6\)"):
        robot.fk(np.zeros((4, 5)))
    with pytest.raises(IkpipeError, match="damping"):
        robot.dls(robot.home, -1.0)


def test_chunked_and_threaded_evaluation_is_exact(monkeypatch):
    """Results must not depend on the chunk size or thread count (DVC byte-identity)."""
    import ikpipe.kinematics.soa as kin

    robot = load_robot("titan2")
    q = random_q(robot, 5000, seed=10)
    reference = robot.fk_jacobian_dls(q, 0.01)
    monkeypatch.setattr(kin, "CHUNK", 333)
    monkeypatch.setattr(kin, "WORKERS", 1)
    for a, b in zip(reference, robot.fk_jacobian_dls(q, 0.01)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("robot", robots(), ids=lambda r: r.name)
def test_one_configuration_per_call_meets_the_same_equations(robot):
    """A call on one configuration takes the per-configuration path (kinematics.SMALL_BATCH)."""
    q, lam = random_q(robot, 12, seed=4), 0.05
    fd = finite_difference_jacobian(robot, q)[:, robot.task_index]
    for k in range(len(q)):
        pose, jac, pinv = (a[0] for a in robot.fk_jacobian_dls(q[k], lam))
        np.testing.assert_allclose(pose, robot.fk(q[k:k + 1])[0], rtol=0, atol=1e-14)
        assert np.abs(jac - fd[k]).max() <= 1e-6
        m = robot.task_dim
        if m <= robot.dof:          # J† (J Jᵀ + λ²I) = Jᵀ
            residual = pinv @ (jac @ jac.T + lam**2 * np.eye(m)) - jac.T
        else:                       # (Jᵀ J + λ²I) J† = Jᵀ
            residual = (jac.T @ jac + lam**2 * np.eye(robot.dof)) @ pinv - jac.T
        assert np.abs(residual).max() <= 1e-12 * max(1.0, np.abs(jac).max() ** 2 * np.abs(pinv).max())


def test_planar_one_configuration_matches_the_closed_forms():
    robot = load_robot("planar3r")
    l1, l2, l3 = (j.a for j in robot.joints)
    q = np.radians([18.0, 70.0, 70.0])
    pose, jac, _ = (a[0] for a in robot.fk_jacobian_dls(q, 0.01))
    c1, c12, c123 = np.cos(q[0]), np.cos(q[0] + q[1]), np.cos(q.sum())
    s1, s12, s123 = np.sin(q[0]), np.sin(q[0] + q[1]), np.sin(q.sum())
    np.testing.assert_allclose(pose[:2, 3], [l1 * c1 + l2 * c12 + l3 * c123, l1 * s1 + l2 * s12 + l3 * s123],
                               rtol=0, atol=1e-15)
    expected_dx = [-(l1 * s1 + l2 * s12 + l3 * s123), -(l2 * s12 + l3 * s123), -l3 * s123]
    np.testing.assert_allclose(jac[robot.task.index("x")], expected_dx, rtol=0, atol=1e-15)


@pytest.mark.parametrize("robot", robots() + [Robot.from_yaml_text(PRISMATIC_YAML.replace(
    "task: [x, y, z, wx, wy, wz]", "task: [x, y, z, wx]"))], ids=lambda r: f"{r.name}-{r.task_dim}")
def test_a_configuration_gets_the_same_bits_alone_as_in_a_large_batch(robot):
    """Labels must not depend on the batch they were computed in (datasets are byte-identical for
    any chunking): the per-configuration path repeats the vectorised path's operations in order."""
    q = random_q(robot, 300, seed=6)
    batch = robot.fk_jacobian_dls(q, 0.03)
    for k in range(len(q)):
        for alone, together in zip(robot.fk_jacobian_dls(q[k], 0.03), batch):
            np.testing.assert_array_equal(alone[0], together[k])


def test_alone_and_in_a_batch_even_the_signs_of_zeros_agree():
    """The corner configurations give exact zeros in the pose; their signs reach the dataset's bytes."""
    for robot in robots():
        corners = np.stack([robot.lower, robot.upper, np.zeros(robot.dof)])
        batch = robot.fk_jacobian_dls(np.repeat(corners, 5, axis=0), 0.01)
        for k in range(3):
            for alone, together in zip(robot.fk_jacobian_dls(corners[k], 0.01), batch):
                assert alone[0].tobytes() == together[5 * k].tobytes()
            assert robot.fk(corners[k])[0].tobytes() == batch[0][5 * k].tobytes()
            assert robot.jacobian(corners[k])[0].tobytes() == batch[1][5 * k].tobytes()
            assert robot.jacobian(corners[k], full=True)[0].tobytes() == \
                robot.jacobian(np.repeat(corners[k:k + 1], 5, axis=0), full=True)[0].tobytes()


def test_the_bundled_robots_keep_their_kinematics_hash():
    """Hashes of the robot files before base and tool transforms existed: datasets and models
    made then stay valid."""
    assert load_robot("planar3r").kinematics_hash == "939ece75b398107362ff286acb81c5c390dc7a7a503bc7da8c84ce588a4af0ff"
    assert load_robot("titan2").kinematics_hash == "20b1fd892bd13ea5818f532aeb5caa5229e464d8a281302b2dd9a0c27a33d52a"
    assert load_robot("wam7").kinematics_hash == "c6482809059f115ce588b5075fb0ca6f43dedfaa9b211475a27d24ab6f387980"


BASE_TOOL_YAML = PRISMATIC_YAML + """base: {xyz: [0.3, -0.2, 0.1], rpy_deg: [20, -35, 110]}
tool: {xyz: [0.05, 0.02, 0.15], rpy_deg: [-60, 10, 45]}
"""


def rpy_matrix(roll, pitch, yaw):
    """Rz(yaw)·Ry(pitch)·Rx(roll) from elementary rotations (degrees)."""
    r, p, y = np.radians([roll, pitch, yaw])
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def homogeneous(xyz, rpy_deg):
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rpy_matrix(*rpy_deg), xyz
    return out


def test_base_and_tool_transforms_wrap_the_dh_chain():
    plain, moved = Robot.from_yaml_text(PRISMATIC_YAML), Robot.from_yaml_text(BASE_TOOL_YAML)
    base, tool = homogeneous([0.3, -0.2, 0.1], [20, -35, 110]), homogeneous([0.05, 0.02, 0.15], [-60, 10, 45])
    q = random_q(plain, 300, seed=10)
    np.testing.assert_allclose(moved.fk(q), base @ plain.fk(q) @ tool, atol=1e-14)
    frames = moved.frames(q)
    np.testing.assert_allclose(frames[:, 0], np.broadcast_to(base, (300, 4, 4)), atol=1e-15)
    np.testing.assert_allclose(frames[:, 1:-1], base @ plain.frames(q)[:, 1:-1], atol=1e-14)
    np.testing.assert_array_equal(frames[:, -1], moved.fk(q))
    assert moved.kinematics_hash != plain.kinematics_hash


def test_jacobian_with_base_and_tool_matches_finite_differences_on_both_paths():
    robot = Robot.from_yaml_text(BASE_TOOL_YAML)
    q = random_q(robot, 200, seed=11)
    expected = finite_difference_jacobian(robot, q)
    assert np.abs(robot.jacobian(q, full=True) - expected).max() <= 1e-6
    pose, jac, pinv = robot.fk_jacobian_dls(q[:3], 0.05)        # the per-configuration path
    np.testing.assert_allclose(pose, robot.fk(q[:3]), atol=1e-14)
    assert np.abs(jac - expected[:3]).max() <= 1e-6
    np.testing.assert_allclose(pinv, robot.fk_jacobian_dls(q, 0.05)[2][:3], atol=1e-12)


@pytest.mark.parametrize("field, message", [
    ("base: [1, 2, 3]", "base must be a mapping"),
    ("tool: {xyz: [0, 0]}", "'xyz' must list 3 numbers"),
    ("tool: {xyz: [0, 0, 0], rpy: [0, 0, 0]}", "unknown field 'rpy'"),
    ("base: {rpy_deg: [0, 0, 1000]}", "implausible"),
])
def test_bad_base_or_tool_fields_are_refused(field, message):
    with pytest.raises(IkpipeError, match=message):
        Robot.from_yaml_text(PRISMATIC_YAML + field + "\n")
