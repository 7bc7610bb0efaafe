"""Table 6-3's error columns and Table 6-4's timing, checked against direct computations."""

import math

import numpy as np
import pytest

from conftest import STUDY_TRAJECTORIES
from ikpipe.evaluation.metrics import (compare, dls_svd, error_curves, path_length, summarise, time_ik,
                                       timing_metrics)
from ikpipe.evaluation.rollout import Track, dls_predictor, track
from ikpipe.evaluation.trajectories import build
from ikpipe.kinematics import load_robot

PLANAR = load_robot("planar3r")
TITAN = load_robot("titan2")


def fake_track(q, pinv, command):
    return Track("open", 0.0, q, pinv, command, np.zeros_like(q), np.zeros(q.shape, dtype=bool))


def test_svd_dls_equals_the_normal_equations():
    rng = np.random.default_rng(1)
    for robot in (PLANAR, TITAN):
        q = rng.uniform(robot.lower, robot.upper, size=(20, robot.dof))
        jac = robot.jacobian(q)
        lam = 0.05
        direct = np.stack([j.T @ np.linalg.inv(j @ j.T + lam**2 * np.eye(len(j))) for j in jac])
        np.testing.assert_allclose(dls_svd(jac, lam), direct, atol=1e-10)


def test_exact_inverse_path_has_zero_cartesian_velocity_error_and_direct_position_error():
    traj = build(PLANAR, "circle", {**STUDY_TRAJECTORIES["planar3r"]["circle"], "duration": 2.0})
    trk = track(PLANAR, dls_predictor(PLANAR, 0.0), traj)
    curves = error_curves(PLANAR, traj, trk, 0.0)
    assert np.max(np.abs(curves["vel_err"])) < 1e-10              # J J† = I away from singularities
    c = np.cumsum(trk.q, axis=1)                                  # eq. 5.1 written out
    fk = np.stack([np.cos(c).sum(axis=1), np.sin(c).sum(axis=1)], axis=1)
    np.testing.assert_allclose(curves["pos_err"], fk - traj.x_d, atol=1e-12)
    assert "ori_err" not in curves


def test_orientation_error_is_the_rotation_angle_between_desired_and_reached():
    traj = build(TITAN, "path3d", {**STUDY_TRAJECTORIES["titan2"]["path3d"], "duration": 0.05})
    q = np.repeat(TITAN.home[None], traj.steps, axis=0)
    q[:, 5] += 0.1                                                # roll the tool by 0.1 rad
    pinv = TITAN.dls(q, 0.01)
    curves = error_curves(TITAN, traj, fake_track(q, pinv, traj.xdot_d), 0.01)
    np.testing.assert_allclose(curves["ori_err"], 0.1, atol=1e-12)
    np.testing.assert_allclose(curves["pos_err"], TITAN.fk(q)[:, :3, 3] - traj.x_d[:, :3], atol=1e-12)
    np.testing.assert_allclose(curves["ang_vel_err"], 0.0)        # held still, ω_d = 0


def test_summary_is_max_abs_and_rms():
    curves = {"pos_err": np.array([[3.0, -4.0], [0.0, 0.0]]), "pinv_err": np.array([[1.0], [-3.0]])}
    trk = fake_track(np.zeros((2, 3)), np.zeros((2, 3, 2)), np.zeros((2, 2)))
    out = summarise(curves, trk)
    assert out["pos_err_max"] == 4.0 and out["pos_err_rms"] == pytest.approx(np.sqrt(25 / 4))
    assert out["pos_err_norm_max"] == 5.0 and out["pos_err_final"] == 0.0
    assert out["pinv_err_max"] == 3.0 and out["pinv_err_rms"] == pytest.approx(np.sqrt(5.0))
    assert out["clamps"] == 0


def test_compare_prefixes_the_reference_and_forms_ratios():
    out = compare({"pos_err_max": 2.0, "pinv_err_max": 0.1, "clamps": 0},
                  {"pos_err_max": 0.5, "pinv_err_max": 0.0, "clamps": 0})
    assert out["dls_pos_err_max"] == 0.5 and out["pos_err_max_ratio"] == 4.0
    assert "dls_pinv_err_max" not in out and "clamps_ratio" not in out


def test_timing_measures_every_method_and_totals_are_per_step_times_steps():
    traj = build(PLANAR, "circle", {**STUDY_TRAJECTORIES["planar3r"]["circle"], "duration": 0.2})
    per = time_ik(PLANAR, dls_predictor(PLANAR, 0.01), np.repeat(PLANAR.home[None], 10, axis=0),
                  traj.xdot_d[:10], 0.01, repeats=2)
    assert set(per) == {"model_us", "svd_us", "chol_us"} and all(v > 0 for v in per.values())
    out = timing_metrics(per, 1001)
    assert out["svd_total_ms"] == pytest.approx(per["svd_us"] * 1001 / 1000)
    assert out["svd_over_model"] == pytest.approx(per["svd_us"] / per["model_us"])


def test_pinv_error_is_split_into_the_linear_and_the_angular_task_columns():
    rng = np.random.default_rng(4)
    delta = rng.normal(scale=1e-3, size=(6, 6))
    delta[:, :3] *= 0.1                                           # linear columns: 10× smaller
    traj = build(TITAN, "path3d", {**STUDY_TRAJECTORIES["titan2"]["path3d"], "duration": 0.2})
    exact = dls_predictor(TITAN, 0.01)
    trk = track(TITAN, lambda q: exact(q) + delta.reshape(1, -1), traj)
    out = summarise(error_curves(TITAN, traj, trk, 0.01), trk)
    assert out["pinv_lin_err_max"] == pytest.approx(np.max(np.abs(delta[:, :3])), abs=1e-12)
    assert out["pinv_ang_err_max"] == pytest.approx(np.max(np.abs(delta[:, 3:])), abs=1e-12)
    assert out["pinv_lin_err_rms"] == pytest.approx(np.sqrt(np.mean(delta[:, :3] ** 2)), rel=1e-8)
    assert out["pinv_ang_err_rms"] == pytest.approx(np.sqrt(np.mean(delta[:, 3:] ** 2)), rel=1e-8)
    assert out["pinv_err_max"] == pytest.approx(np.max(np.abs(delta)), abs=1e-12)
    assert not any(k.startswith("dls_pinv") for k in compare(out, out))


def test_a_planar_task_has_only_linear_columns():
    traj = build(PLANAR, "circle", {**STUDY_TRAJECTORIES["planar3r"]["circle"], "duration": 1.0})
    exact = dls_predictor(PLANAR, 0.01)
    trk = track(PLANAR, lambda q: exact(q) * 1.01, traj)
    out = summarise(error_curves(PLANAR, traj, trk, 0.01), trk)
    assert out["pinv_lin_err_max"] == out["pinv_err_max"] and "pinv_ang_err_max" not in out


def test_relative_position_error_divides_by_the_commanded_path_length():
    spec = STUDY_TRAJECTORIES["planar3r"]["circle"]
    traj = build(PLANAR, "circle", spec)
    segments = traj.steps - 1                                     # equal chords of one full turn
    chords = segments * 2 * spec["radius"] * math.sin(math.pi / segments)
    assert path_length(PLANAR, traj) == pytest.approx(chords, rel=1e-12)
    trk = track(PLANAR, dls_predictor(PLANAR, 0.01), traj)
    curves = error_curves(PLANAR, traj, trk, 0.01)
    out = summarise(curves, trk, path_length=chords)
    assert out["pos_err_rel_max"] == pytest.approx(np.max(np.hypot(*curves["pos_err"].T)) / chords, rel=1e-12)
    assert "pos_err_rel_max" not in summarise(curves, trk)
