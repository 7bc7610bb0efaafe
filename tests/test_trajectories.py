"""Trajectories of thesis chapter 6 and the WAM → Titan teleoperation twist (§3.3)."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import REPO, STUDY_TRAJECTORIES
from ikpipe.errors import IkpipeError
from ikpipe.evaluation.trajectories import build, build_all
from ikpipe.kinematics import load_robot
from ikpipe.params import eval_settings, read_params

PLANAR = load_robot("planar3r")
TITAN = load_robot("titan2")
WAM = load_robot("wam7")


def spec(robot, name, **over):
    return {**STUDY_TRAJECTORIES[robot.name][name], **over}


def central_difference(x, dt):
    return (x[2:] - x[:-2]) / (2 * dt)


def test_planar_circle_starts_at_the_thesis_home_and_has_radius_0_3():
    traj = build(PLANAR, "circle", spec(PLANAR, "circle"))
    q_home = np.radians([18, 70, 70])
    # eq. 5.1 written out: the end-effector position of the home pose 18°/70°/70°
    c = np.cumsum(q_home)
    home_xy = np.array([np.cos(c).sum(), np.sin(c).sum()])
    np.testing.assert_allclose(traj.x_d[0], home_xy, atol=1e-12)
    assert traj.steps == 1001 and traj.dt == 0.01 and traj.t[-1] == pytest.approx(10.0)
    center = traj.x_d[:-1].mean(axis=0)            # mean over one full turn at constant speed
    np.testing.assert_allclose(np.linalg.norm(traj.x_d - center, axis=1), 0.3, atol=1e-9)
    np.testing.assert_allclose(traj.x_d[-1], traj.x_d[0], atol=1e-12)  # closed
    np.testing.assert_allclose(np.linalg.norm(traj.xdot_d, axis=1), 2 * math.pi * 0.3 / 10, rtol=1e-12)
    np.testing.assert_allclose(central_difference(traj.x_d, traj.dt), traj.xdot_d[1:-1], atol=1e-5)
    assert traj.R_d is None


def test_planar_rectangle_is_0_4_by_0_3_at_constant_speed():
    traj = build(PLANAR, "rectangle", spec(PLANAR, "rectangle"))
    span = traj.x_d.max(axis=0) - traj.x_d.min(axis=0)
    np.testing.assert_allclose(span, [0.4, 0.3], atol=1e-12)
    np.testing.assert_allclose(traj.x_d[0], PLANAR.fk(PLANAR.home)[0, :2, 3], atol=1e-12)
    speed = np.linalg.norm(traj.xdot_d[:-1], axis=1)
    np.testing.assert_allclose(speed, 1.4 / 10.0, rtol=1e-12)
    # every sample lies on the rectangle's boundary, and each velocity runs along its edge
    rel = traj.x_d - traj.x_d[0]
    on_x_edge = np.isclose(rel[:, 1], 0.0, atol=1e-12) | np.isclose(rel[:, 1], 0.3, atol=1e-12)
    on_y_edge = np.isclose(rel[:, 0], 0.0, atol=1e-12) | np.isclose(rel[:, 0], 0.4, atol=1e-12)
    assert np.all(on_x_edge | on_y_edge)
    moving_x = np.abs(traj.xdot_d[:-1, 0]) > 0
    assert np.all(on_x_edge[:-1][moving_x]) and np.all(on_y_edge[:-1][~moving_x])


def test_titan_path3d_is_closed_smooth_and_holds_orientation():
    traj = build(TITAN, "path3d", spec(TITAN, "path3d"))
    assert traj.steps == 4001 and traj.dt == 0.005        # 20 s at 200 Hz
    home = TITAN.fk(np.radians([0, 60, -110, 30, 0, 0]))[0]
    np.testing.assert_allclose(traj.x_d[0, :3], home[:3, 3], atol=1e-12)
    np.testing.assert_allclose(traj.x_d[-1, :3], home[:3, 3], atol=1e-9)
    np.testing.assert_allclose(traj.xdot_d[[0, -1]], 0.0, atol=1e-12)      # starts and ends at rest
    np.testing.assert_allclose(traj.xdot_d[:, 3:], 0.0)                     # ω_d = 0
    np.testing.assert_allclose(traj.R_d, np.broadcast_to(home[:3, :3], traj.R_d.shape), atol=1e-15)
    assert np.ptp(traj.x_d[:, 2]) == pytest.approx(5.0, rel=1e-3)          # vertical amplitude ~5 in
    np.testing.assert_allclose(central_difference(traj.x_d[:, :3], traj.dt), traj.xdot_d[1:-1, :3], atol=1e-3)


def test_titan_rectangle_lies_in_a_plane_tilted_by_tilt_deg():
    traj = build(TITAN, "rectangle", spec(TITAN, "rectangle", tilt_deg=30.0))
    pts = traj.x_d[:, :3] - traj.x_d[:, :3].mean(axis=0)
    normal = np.linalg.svd(pts)[2][-1]
    assert np.linalg.svd(pts, compute_uv=False)[-1] < 1e-9                 # planar
    assert math.degrees(math.acos(abs(normal[2]))) == pytest.approx(30.0, abs=1e-9)


def test_teleop_twist_equals_finite_differences_of_wam_fk_in_titan_units():
    rot_deg = [10.0, -20.0, 35.0]
    s = spec(TITAN, "teleop", duration=4.0, motion_scale=0.5, base_rotation_deg=rot_deg)
    traj = build(TITAN, "teleop", s)
    # WAM joint motion written independently: q_w = home + a (1 − cos(2π n t / T)) / 2
    amp, harm = np.radians(s["amplitude_deg"]), np.array(s["harmonics"])

    def q_wam(t):
        return WAM.home + amp * 0.5 * (1 - np.cos(2 * np.pi * np.outer(t, harm) / 4.0))

    h = 1e-5
    t = traj.t[1:-1]
    plus, minus = WAM.fk(q_wam(t + h)), WAM.fk(q_wam(t - h))
    rot = Rotation.from_euler("xyz", rot_deg, degrees=True).as_matrix()
    v_fd = (plus[:, :3, 3] - minus[:, :3, 3]) / (2 * h) * 0.5 / 0.0254 @ rot.T     # m/s → in/s, scaled
    w_fd = Rotation.from_matrix(plus[:, :3, :3] @ minus[:, :3, :3].transpose(0, 2, 1)).as_rotvec() / (2 * h) @ rot.T
    np.testing.assert_allclose(traj.xdot_d[1:-1, :3], v_fd, atol=1e-6)
    np.testing.assert_allclose(traj.xdot_d[1:-1, 3:], w_fd, atol=1e-6)
    np.testing.assert_allclose(traj.x_d[0, :3], TITAN.fk(TITAN.home)[0, :3, 3], atol=1e-12)
    assert np.max(np.abs(traj.xdot_d[:, :3])) > 0.1                        # it does move


def test_dt_must_be_positive():
    for dt in (0.0, -0.01):
        with pytest.raises(IkpipeError, match="dt"):
            build(PLANAR, "circle", spec(PLANAR, "circle", dt=dt))


def test_unknown_trajectory_name_lists_the_known_kinds():
    with pytest.raises(IkpipeError, match="known kinds: circle, path3d, rectangle, teleop"):
        build(PLANAR, "spiral", {"dt": 0.01, "duration": 1.0})


def test_trajectory_leaving_the_workspace_says_where_and_when():
    with pytest.raises(IkpipeError, match=r"leaves the workspace of planar3r at t = \d+\.\d+ s: point"):
        build(PLANAR, "circle", spec(PLANAR, "circle", radius=1.0, center_angle_deg=90.0))


def test_motion_outside_the_task_rows_is_refused():
    with pytest.raises(IkpipeError, match="moves along z"):
        build(PLANAR, "rectangle", spec(PLANAR, "rectangle", tilt_deg=20.0))


def test_titan_circle_turns_once_about_a_centre_at_center_angle_deg():
    s = spec(TITAN, "circle")
    traj = build(TITAN, "circle", s)
    # written out: the centre lies r along Rz(yaw)·(cos φ0, sin φ0, 0) from the start (tilt 0, yaw 0)
    p0 = TITAN.fk(TITAN.home)[0, :3, 3]
    phi0, r, w = math.radians(s["center_angle_deg"]), s["radius"], 2 * math.pi / s["duration"]
    centre = p0 + r * np.array([math.cos(phi0), math.sin(phi0), 0.0])
    ang = phi0 + math.pi + w * traj.t
    expected = centre + r * np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1)
    np.testing.assert_allclose(traj.x_d[:, :3], expected, atol=1e-12)
    np.testing.assert_allclose(traj.xdot_d[:, :3], r * w * np.stack([-np.sin(ang), np.cos(ang), 0 * ang], axis=1),
                               atol=1e-12)


def test_every_robot_gets_the_trajectories_params_yaml_defines_in_its_order():
    settings = eval_settings(read_params(REPO / "params.yaml"))
    for robot in (PLANAR, TITAN, WAM):
        built = build_all(robot, settings)
        assert [t.name for t in built] == list(STUDY_TRAJECTORIES[robot.name])
        for traj in built:
            definition = STUDY_TRAJECTORIES[robot.name][traj.name]
            assert traj.kind == definition.get("kind", traj.name) and traj.dt == definition["dt"]
            assert traj.steps == round(definition["duration"] / definition["dt"]) + 1


def test_the_wams_teleop_path_is_the_master_motion_through_its_own_kinematics():
    # slave = master, motion scale 1, no base rotation: the commanded pose is FK of the §3.3 joint
    # motion q(t) = home + a (1 - cos(2π n t / T)) / 2, written out here
    spec = STUDY_TRAJECTORIES["wam7"]["teleop"]
    traj = build(WAM, "teleop", spec)
    w = 2 * math.pi * np.array(spec["harmonics"]) / spec["duration"]
    q = WAM.home + np.radians(spec["amplitude_deg"]) * 0.5 * (1 - np.cos(np.outer(traj.t, w)))
    pose = WAM.fk(q)
    np.testing.assert_allclose(traj.x_d[:, :3], pose[:, :3, 3], atol=1e-12)
    np.testing.assert_allclose(traj.R_d, pose[:, :3, :3], atol=1e-12)
    # and its Cartesian velocity is the finite difference of that pose (central, interior steps)
    central = (pose[2:, :3, 3] - pose[:-2, :3, 3]) / (2 * traj.dt)
    np.testing.assert_allclose(traj.xdot_d[1:-1, :3], central, atol=1e-5)


def test_a_null_trajectory_is_dropped_and_a_kind_may_differ_from_the_name():
    section = {"planar3r": {"circle": None, "slow": {**spec(PLANAR, "rectangle"), "kind": "rectangle", "duration": 20.0}}}
    (traj,) = build_all(PLANAR, eval_settings({"eval": {"trajectories": section}}))
    assert (traj.name, traj.kind, traj.steps) == ("slow", "rectangle", 2001)


@pytest.mark.parametrize("definition, message", [
    ({"duration": 10.0, "dt": 0.01}, r"eval.trajectories.planar3r.circle: missing parameter 'center_angle_deg'"),
    ({**spec(PLANAR, "circle"), "speed": 2.0}, r"eval.trajectories.planar3r.circle: unknown parameter 'speed' for a circle"),
    ({**spec(PLANAR, "circle"), "kind": "spiral"}, r"params.yaml: eval.trajectories.planar3r.circle: unknown trajectory kind 'spiral'"),
    ({**spec(PLANAR, "circle"), "duration": 0}, r"eval.trajectories.planar3r.circle: 'duration' must be a number > 0, got 0"),
    ({**spec(PLANAR, "circle"), "dt": "fast"}, r"eval.trajectories.planar3r.circle: 'dt' must be a finite number, got 'fast'"),
    ({**spec(PLANAR, "circle"), "radius": -0.1}, r"'radius' must be a number > 0, got -0.1"),
    ({**spec(PLANAR, "circle"), "yaw_deg": None}, r"'yaw_deg' must be a finite number, got None"),
    ({**spec(PLANAR, "circle"), "duration": 0.01}, r"duration 0.01 s holds fewer than 2 steps of dt = 0.01 s"),
    ([0.3, 10.0], r"eval.trajectories.planar3r.circle must be a mapping"),
])
def test_a_bad_definition_names_the_key(definition, message):
    with pytest.raises(IkpipeError, match=message):
        build_all(PLANAR, eval_settings({"eval": {"trajectories": {"planar3r": {"circle": definition}}}}))


@pytest.mark.parametrize("over, message", [
    ({"amplitude": [6.0, 4.0]}, r"titan2.path3d: 'amplitude' must list three numbers \(x, y, z\), got \[6.0, 4.0\]"),
    ({"amplitude": "big"}, r"'amplitude' must list three numbers"),
])
def test_a_bad_path3d_amplitude_is_refused(over, message):
    with pytest.raises(IkpipeError, match=message):
        build(TITAN, "path3d", spec(TITAN, "path3d", **over))


def test_teleop_definitions_are_checked_against_the_master():
    with pytest.raises(IkpipeError, match=r"titan2.teleop: 'harmonics' must list 7 values, one per wam7 joint"):
        build(TITAN, "teleop", spec(TITAN, "teleop", harmonics=[1, 2]))
    with pytest.raises(IkpipeError, match=r"titan2.teleop: 'motion_scale' must be a number > 0, got 0"):
        build(TITAN, "teleop", spec(TITAN, "teleop", motion_scale=0))


def test_a_robot_without_trajectories_is_refused_with_an_example():
    with pytest.raises(IkpipeError, match=r"eval.trajectories has no trajectory for robot 'titan2'; add one"):
        build_all(TITAN, eval_settings({"eval": {"trajectories": {"planar3r": STUDY_TRAJECTORIES["planar3r"]}}}))
    with pytest.raises(IkpipeError, match=r"eval\.trajectories: Input should be a valid dictionary, got \['circle'\]"):
        eval_settings({"eval": {"trajectories": ["circle"]}})


@pytest.mark.parametrize("name", ["../escape", "a/b", "", "9lives", "x" * 65])
def test_a_trajectory_name_that_is_no_identifier_is_refused(name):
    with pytest.raises(IkpipeError, match="must be an identifier"):
        build_all(PLANAR, eval_settings({"eval": {"trajectories": {"planar3r": {name: {**spec(PLANAR, "circle"), "kind": "circle"}}}}}))
