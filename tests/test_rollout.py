"""Rollout: tracking θ̇ = J†(θ)·ẋ along trajectories (thesis §5.1 eq. 5.4, §6.4.3), open and closed loop."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import STUDY_TRAJECTORIES, trajectories
from ikpipe.errors import IkpipeError
from ikpipe.evaluation import DLSReference, evaluate, plan
from ikpipe.evaluation.metrics import error_curves
from ikpipe.evaluation.reference import fingerprint
from ikpipe.evaluation.rollout import dls_predictor, joint_limit_velocity, track, track_batch
from ikpipe.evaluation.trajectories import Trajectory, build
from ikpipe.kinematics import load_robot
from ikpipe.params import eval_settings

PLANAR = load_robot("planar3r")
TITAN = load_robot("titan2")
TWO_LINK = """
name: twolink
length_unit: m
task: [x, y]
home_deg: [30, 60]
joints:
  - {type: revolute, a: 1.0, alpha_deg: 0, d: 0, min_deg: -180, max_deg: 180}
  - {type: revolute, a: 0.8, alpha_deg: 0, d: 0, min_deg: -180, max_deg: 180}
"""


def circle(robot=PLANAR, **over):
    return build(robot, "circle", {**STUDY_TRAJECTORIES[robot.name]["circle"], **over})


def line(robot, velocity, duration, dt):
    """Straight line from the home end-effector position at constant velocity."""
    t = np.arange(int(round(duration / dt)) + 1) * dt
    p0 = robot.fk(robot.home)[0, :2, 3]
    v = np.asarray(velocity, dtype=float)
    return Trajectory("line", "line", t, p0 + np.outer(t, v), np.tile(v, (len(t), 1)), dt, robot.home.copy())


def two_link_ik(p, a1=1.0, a2=0.8):
    """Closed-form elbow-up (q2 > 0) inverse kinematics of the 2-link arm: p (K, 2) → q (K, 2)."""
    c2 = (np.sum(p**2, axis=1) - a1**2 - a2**2) / (2 * a1 * a2)
    q2 = np.arccos(c2)
    q1 = np.arctan2(p[:, 1], p[:, 0]) - np.arctan2(a2 * np.sin(q2), a1 + a2 * np.cos(q2))
    return np.stack([q1, q2], axis=1)


@pytest.fixture(scope="module")
def two_link(tmp_path_factory):
    path = tmp_path_factory.mktemp("robot") / "twolink.yaml"
    path.write_text(TWO_LINK)
    return load_robot(path)


def test_exact_dls_predictor_has_zero_pinv_and_joint_velocity_error():
    traj = circle(duration=2.0)
    trk = track(PLANAR, dls_predictor(PLANAR, 0.01), traj)
    curves = error_curves(PLANAR, traj, trk, 0.01)
    assert np.max(np.abs(curves["pinv_err"])) < 1e-12
    assert np.max(np.abs(curves["qdot_err"])) < 1e-12


def test_straight_line_with_exact_inverse_matches_closed_form_ik_to_first_order(two_link):
    errors = []
    for dt in (0.004, 0.002):
        traj = line(two_link, [-0.15, 0.1], 2.0, dt)
        trk = track(two_link, dls_predictor(two_link, 0.0), traj)
        errors.append(np.max(np.abs(trk.q - two_link_ik(traj.x_d))))
    assert errors[0] < 2e-3                          # Euler, O(Δt): integration accuracy only
    assert errors[0] / errors[1] == pytest.approx(2.0, rel=0.1)


def test_halving_dt_halves_the_open_loop_drift_of_the_exact_pseudo_inverse():
    drift = []
    for dt in (0.01, 0.005):
        traj = circle(dt=dt)
        trk = track(PLANAR, dls_predictor(PLANAR, 0.0), traj)
        drift.append(np.max(np.linalg.norm(error_curves(PLANAR, traj, trk, 0.0)["pos_err"], axis=1)))
    assert drift[0] / drift[1] == pytest.approx(2.0, rel=0.1)


def test_closed_loop_tracks_better_than_open_loop():
    traj = circle()
    pred = dls_predictor(PLANAR, 0.01)
    err = {}
    for mode in ("open", "closed"):
        trk = track(PLANAR, pred, traj, mode=mode, gain=10.0)
        err[mode] = np.max(np.linalg.norm(error_curves(PLANAR, traj, trk, 0.01)["pos_err"], axis=1))
    assert err["closed"] < 0.1 * err["open"]


def test_closed_loop_corrects_orientation_on_a_6d_task():
    traj = build(TITAN, "path3d", {**STUDY_TRAJECTORIES["titan2"]["path3d"], "duration": 4.0})
    pred = dls_predictor(TITAN, 0.01)
    ori = {mode: error_curves(TITAN, traj, track(TITAN, pred, traj, mode=mode), 0.01)["ori_err"].max()
           for mode in ("open", "closed")}
    assert ori["closed"] < 0.2 * ori["open"]


def test_perturbed_dls_predictor_errors_equal_the_perturbation():
    rng = np.random.default_rng(0)
    delta = rng.normal(scale=1e-3, size=(3, 2))
    exact = dls_predictor(PLANAR, 0.01)
    traj = circle(duration=2.0)
    trk = track(PLANAR, lambda q: exact(q) + delta.reshape(1, -1), traj)
    curves = error_curves(PLANAR, traj, trk, 0.01)
    np.testing.assert_allclose(curves["pinv_err"], np.broadcast_to(-delta.reshape(1, -1), (traj.steps, 6)),
                               atol=1e-12)
    np.testing.assert_allclose(curves["qdot_err"], -traj.xdot_d @ delta.T, atol=1e-12)


def test_joint_limits_are_clamped_and_counted_but_continuous_joints_are_exempt():
    dt, steps = 0.01, 501                        # 5 s at ω_z = 1 rad/s
    t = np.arange(steps) * dt
    xdot = np.zeros((steps, 6))
    xdot[:, 5] = 1.0
    R0 = TITAN.fk(TITAN.home)[0, :3, :3]
    traj = Trajectory("spin", "spin", t, np.zeros((steps, 6)), xdot, dt, TITAN.home.copy(),
                      np.repeat(R0[None], steps, axis=0))
    pinv = np.zeros((6, 6))
    pinv[4, 5] = 1.0                              # yaw (±90°) follows ω_z
    pinv[5, 5] = 1.0                              # roll (continuous) follows ω_z
    trk = track(TITAN, lambda q: pinv.reshape(1, -1), traj)
    q5 = trk.q[:, 4]
    assert q5.max() == pytest.approx(math.pi / 2) and np.all(q5 <= math.pi / 2)
    expected = int(np.count_nonzero(TITAN.home[4] + dt * np.arange(1, steps) > math.pi / 2))
    assert trk.clamps == expected > 0
    assert not trk.clamped[:, 5].any()
    assert trk.q[-1, 5] == pytest.approx(5.0)     # beyond ±180°: not clamped
    assert np.all(trk.qdot[trk.clamped[:, 4], 4] < 1.0)   # applied velocity reflects the clamp


def test_predictor_for_another_robot_is_rejected():
    wrong = dls_predictor(TITAN, 0.01)
    with pytest.raises(IkpipeError, match="another robot"):
        track(PLANAR, lambda q: wrong(np.zeros((1, 6))), circle(duration=1.0))


def test_bad_dt_gain_and_mode_are_rejected():
    traj = circle(duration=1.0)
    pred = dls_predictor(PLANAR, 0.01)
    bad = Trajectory(traj.name, traj.kind, traj.t, traj.x_d, traj.xdot_d, 0.0, traj.q0)
    with pytest.raises(IkpipeError, match="dt must be > 0"):
        track(PLANAR, pred, bad)
    with pytest.raises(IkpipeError, match="unstable"):
        track(PLANAR, pred, traj, mode="closed", gain=500.0)
    with pytest.raises(IkpipeError, match="unknown tracking mode"):
        track(PLANAR, pred, traj, mode="sideways")


@pytest.mark.parametrize("mode", ["open", "closed"])
def test_a_non_finite_prediction_halts_only_its_path_and_is_counted(mode):
    # a J† with a NaN (a model far outside its data) stops the arm where it is: zero joint velocity,
    # J† recorded as zero, the step counted; the other path of the batch is tracked as if alone
    exact = dls_predictor(PLANAR, 0.01)
    base = circle(duration=1.0)
    other = shifted(base, PLANAR.home + 0.1, "other")
    stop, calls = 30, []

    def predictor(q):
        out = exact(q)
        if len(calls) >= stop:
            out[0, 2] = np.nan                   # row 0 is base (equal lengths keep the batch order)
        calls.append(len(q))
        return out
    trk, kept = track_batch(PLANAR, predictor, [base, other], mode=mode)
    alone, other_alone = (track(PLANAR, exact, traj, mode=mode) for traj in (base, other))
    np.testing.assert_array_equal(trk.q[:stop + 1], alone.q[:stop + 1])
    np.testing.assert_array_equal(trk.q[stop:], np.broadcast_to(alone.q[stop], trk.q[stop:].shape))
    assert trk.halted_steps == base.steps - stop and not trk.halted[:stop].any()
    assert np.all(trk.pinv[stop:] == 0) and np.all(trk.qdot[stop:] == 0) and trk.clamps == 0
    for name in ("q", "pinv", "command", "qdot", "clamped"):
        np.testing.assert_array_equal(getattr(kept, name), getattr(other_alone, name))
    assert kept.halted_steps == 0 and alone.halted_steps == 0
    # the halted arm falls behind the moving target: a finite, large position error at the end
    curves = error_curves(PLANAR, base, trk, 0.01)
    assert np.all(np.isfinite(curves["pos_err"])) and np.linalg.norm(curves["pos_err"][-1]) > 0.05


def test_evaluate_counts_halted_steps_and_keeps_every_metric_finite():
    settings = eval_settings({"eval": {"trajectories": trajectories({"planar3r": {"circle": {"duration": 1.0}}}),
                                       "timing_repeats": 1, "timing_steps": 5, "suite": {"count": 2, "duration": 1.0}}})
    exact = dls_predictor(PLANAR, 0.01)
    home = PLANAR.home

    def predictor(q):                          # broken beyond 0.2 rad of the home pose
        out = exact(q)
        out[np.linalg.norm(q - home, axis=1) > 0.2] = np.inf
        return out
    metrics, _ = evaluate(predictor, plan(PLANAR, settings), DLSReference(PLANAR, 0.01), timing=False)
    reference, _ = evaluate(None, plan(PLANAR, settings), DLSReference(PLANAR, 0.01), timing=False)
    assert metrics["circle.open.halted_steps"] > 0 and metrics["circle.closed.halted_steps"] > 0
    assert reference["circle.open.halted_steps"] == 0 == reference["suite.open.halted_steps"]
    assert set(metrics) == set(reference)
    assert all(math.isfinite(v) for v in metrics.values())
    assert metrics["circle.open.pos_err_max"] > 10 * reference["circle.open.pos_err_max"]


def test_evaluate_reports_the_same_metric_names_for_a_model_and_the_reference():
    settings = eval_settings({"eval": {
        "trajectories": trajectories({"planar3r": {"circle": {"duration": 1.0}, "rectangle": {"duration": 1.0}}}),
        "timing_repeats": 1, "timing_steps": 20, "suite": {"count": 2, "duration": 1.0}}})
    exact = dls_predictor(PLANAR, 0.01)
    ref, _ = evaluate(None, plan(PLANAR, settings), DLSReference(PLANAR, 0.01))
    model, results = evaluate(lambda q: exact(q) * 1.01, plan(PLANAR, settings), DLSReference(PLANAR, 0.01))
    assert set(ref) == set(model)
    assert ref["circle.open.pos_err_max_ratio"] == pytest.approx(1.0)
    assert model["circle.open.pinv_err_max"] > 0 and ref["circle.open.pinv_err_max"] < 1e-12
    assert model["circle.open.dls_pos_err_max"] == pytest.approx(ref["circle.open.pos_err_max"])
    assert {"circle.time.model_us", "circle.time.svd_us", "circle.time.chol_us"} <= set(model)
    assert [r.traj.name for r in results] == ["circle", "rectangle"]
    assert model["suite.paths"] == ref["suite.paths"] == 2
    assert ref["suite.open.pos_err_max_p95_ratio"] == 1.0


def euler_reference(robot, predictor, traj, mode, gain):
    """θ_{k+1} = clip(θ_k + J†(θ_k)·(ẋ_d,k + K·e_k)·Δt), written out step by step: e_k = x_d,k − p(θ_k)
    and, for angular rows, the rotation vector of R_d,k·R(θ_k)ᵀ (K = 0 in open loop)."""
    lin = [i for i in robot.task_index if i < 3]
    ang = [i - 3 for i in robot.task_index if i >= 3]
    lower = np.where(robot.continuous, -np.inf, robot.lower)
    upper = np.where(robot.continuous, np.inf, robot.upper)
    q = [traj.q0.copy()]
    clamps = 0
    for k in range(traj.steps - 1):
        u = traj.xdot_d[k].copy()
        if mode == "closed":
            pose = robot.fk(q[-1])[0]
            e = list(traj.x_d[k, : len(lin)] - pose[lin, 3])
            if ang:
                e += list(Rotation.from_matrix(traj.R_d[k] @ pose[:3, :3].T).as_rotvec()[ang])
            u = u + gain * np.array(e)
        nxt = q[-1] + predictor(q[-1][None])[0].reshape(robot.dof, robot.task_dim) @ u * traj.dt
        clamps += int(np.count_nonzero((nxt < lower) | (nxt > upper)))
        q.append(np.clip(nxt, lower, upper))
    return np.array(q), clamps


def shifted(traj, q0, name):
    """``traj`` started from ``q0`` instead: the same commanded velocities, positions moved with the start."""
    robot = TITAN if traj.R_d is not None else PLANAR
    delta = np.zeros(traj.x_d.shape[1])
    n_lin = sum(1 for i in robot.task_index if i < 3)
    delta[:n_lin] = (robot.fk(q0)[0, :3, 3] - robot.fk(traj.q0)[0, :3, 3])[robot.task_index[:n_lin]]
    R_d = None if traj.R_d is None else traj.R_d @ (robot.fk(traj.q0)[0, :3, :3].T @ robot.fk(q0)[0, :3, :3])
    return Trajectory(name, traj.kind, traj.t, traj.x_d + delta, traj.xdot_d, traj.dt, q0, R_d)


@pytest.mark.parametrize("mode", ["open", "closed"])
def test_track_batch_equals_step_by_step_euler_for_each_path(mode):
    rng = np.random.default_rng(3)
    exact = dls_predictor(PLANAR, 0.01)
    base = circle(duration=1.0)
    trajs = [base] + [shifted(base, PLANAR.home + rng.normal(scale=0.2, size=3), f"c{i}") for i in range(3)]
    calls = []

    def predictor(q):
        calls.append(q.shape)
        return exact(q) * 1.02
    tracks = track_batch(PLANAR, predictor, trajs, mode=mode, gain=10.0)
    assert calls == [(4, 3)] * base.steps                      # lockstep: one call per step for all paths
    for traj, trk in zip(trajs, tracks):
        q, clamps = euler_reference(PLANAR, lambda q: exact(q) * 1.02, traj, mode, 10.0)
        np.testing.assert_allclose(trk.q, q, rtol=0, atol=1e-12)
        assert trk.clamps == clamps
        single = track(PLANAR, lambda q: exact(q) * 1.02, traj, mode=mode, gain=10.0)
        for name in ("q", "pinv", "command", "qdot", "clamped"):
            np.testing.assert_allclose(getattr(trk, name), getattr(single, name), rtol=0, atol=1e-12)


def test_track_batch_closed_loop_with_orientation_and_clamps_matches_the_euler_reference():
    base = build(TITAN, "path3d", {**STUDY_TRAJECTORIES["titan2"]["path3d"], "duration": 0.5})
    near_limit = TITAN.home.copy()
    near_limit[4] = math.pi / 2 - 1e-3                        # yaw 0.06° from its limit: clamps
    trajs = [base, shifted(base, near_limit, "limit")]
    exact = dls_predictor(TITAN, 0.01)
    pinv = np.zeros((6, 6))
    pinv[4, 3:] = 1.0                                         # yaw follows every angular row

    def predictor(q):
        return exact(q) + pinv.reshape(1, -1) * 0.3
    tracks = track_batch(TITAN, predictor, trajs, mode="closed", gain=10.0)
    assert tracks[1].clamps > 0
    for traj, trk in zip(trajs, tracks):
        q, clamps = euler_reference(TITAN, predictor, traj, "closed", 10.0)
        np.testing.assert_allclose(trk.q, q, rtol=0, atol=1e-12)
        assert trk.clamps == clamps


def test_track_batch_mixes_lengths_time_steps_and_modes_each_as_tracked_alone():
    rng = np.random.default_rng(5)
    exact = dls_predictor(PLANAR, 0.01)
    trajs = [circle(duration=1.0), circle(duration=0.4, dt=0.005),
             shifted(circle(duration=0.7, dt=0.02), PLANAR.home + rng.normal(scale=0.2, size=3), "c2")]
    modes = ["closed", "open", "closed"]
    calls = []

    def predictor(q):
        calls.append(len(q))
        return exact(q) * 1.02
    tracks = track_batch(PLANAR, predictor, trajs, mode=modes, gain=10.0)
    lengths = sorted((traj.steps for traj in trajs), reverse=True)
    assert calls == [sum(n > k for n in lengths) for k in range(lengths[0])]   # a path leaves after its steps
    for traj, mode, trk in zip(trajs, modes, tracks):
        assert trk.mode == mode and trk.q.shape == (traj.steps, 3)
        q, clamps = euler_reference(PLANAR, lambda q: exact(q) * 1.02, traj, mode, 10.0)
        np.testing.assert_allclose(trk.q, q, rtol=0, atol=1e-12)
        assert trk.clamps == clamps


def test_track_batch_refuses_bad_batches():
    with pytest.raises(IkpipeError, match="2 modes for 1 trajectories"):
        track_batch(PLANAR, dls_predictor(PLANAR, 0.01), [circle(duration=1.0)], mode=["open", "closed"])
    with pytest.raises(IkpipeError, match="at least one trajectory"):
        track_batch(PLANAR, dls_predictor(PLANAR, 0.01), [])


def test_outside_steps_count_the_tracked_configurations_the_guard_rejects():
    settings = eval_settings({"eval": {"trajectories": trajectories({"planar3r": {"circle": {"duration": 1.0}, "rectangle": None}}),
                                       "suite": None}})
    threshold = PLANAR.home[0] + 0.05
    calls = []

    def status(q):
        calls.append(len(q))
        return (q[:, 0] > threshold).astype(np.int64)
    out, results = evaluate(None, plan(PLANAR, settings), DLSReference(PLANAR, 0.01), timing=False, region_status=status)
    trk = results[0].tracks["open"]
    assert out["circle.open.outside_steps"] == np.count_nonzero(trk.q[:, 0] > threshold) > 0
    assert out["circle.open.dls_outside_steps"] == out["circle.open.outside_steps"]
    assert all(n == trk.q.shape[0] for n in calls) and len(calls) == 4   # one vectorised call per track
    plain, _ = evaluate(None, plan(PLANAR, settings), DLSReference(PLANAR, 0.01), timing=False)
    assert plain["circle.open.outside_steps"] == 0 and "suite.paths" not in plain


# -- the DLS reference's joint-limit null-space term (redundant arms) ------------------------------------

WAM = load_robot("wam7")


def wam_circle():
    return build(WAM, "circle", {"radius": 0.08, "center_angle_deg": 0.0, "yaw_deg": 0.0, "tilt_deg": 0.0,
                                 "duration": 2.0, "dt": 0.01})


def test_joint_limit_velocity_is_minus_gain_times_the_finite_difference_gradient_of_the_range_cost():
    q = np.random.default_rng(3).uniform(WAM.lower, WAM.upper, (5, WAM.dof))
    centre, half = 0.5 * (WAM.lower + WAM.upper), 0.5 * (WAM.upper - WAM.lower)

    def cost(qq):   # H(q) = ½ Σ ((q_i − c_i)/h_i)², written out independently
        return 0.5 * np.sum(((qq - centre) / half) ** 2, axis=-1)

    step = 1e-6
    grad = np.stack([(cost(q + step * e) - cost(q - step * e)) / (2 * step) for e in np.eye(WAM.dof)], axis=1)
    np.testing.assert_allclose(joint_limit_velocity(WAM, 0.7)(q), -0.7 * grad, rtol=1e-7, atol=1e-9)


def test_the_null_space_term_adds_exactly_the_projection_of_the_secondary_velocity_onto_null_J():
    # with the exact pseudo-inverse (SVD, no damping) the added joint velocity must be Z Zᵀ θ̇₀, Z an
    # orthonormal basis of null(J) from scipy: no task motion, only self-motion
    from scipy.linalg import null_space

    from ikpipe.kinematics import pinv_svd

    def exact(q):
        return pinv_svd(WAM.jacobian(q)).reshape(len(q), -1)

    secondary = joint_limit_velocity(WAM, 2.0)
    traj = wam_circle()
    plain = track(WAM, exact, traj)
    with_term = track(WAM, exact, traj, null_space=secondary)
    k = 0   # the same start: the first step's velocities differ by exactly the projected term
    jac = WAM.jacobian(traj.q0[None])[0]
    basis = null_space(jac)
    assert basis.shape == (7, 1)
    expected = basis @ basis.T @ secondary(traj.q0[None])[0]
    np.testing.assert_allclose(with_term.qdot[k] - plain.qdot[k], expected, atol=1e-12)
    assert np.linalg.norm(expected) > 1e-3                       # the term really moves the arm
    np.testing.assert_allclose(jac @ (with_term.qdot[k] - plain.qdot[k]), 0.0, atol=1e-12)
    # along the whole path the task motion is the same to first order in dt, the joints are not
    pos = lambda trk: WAM.fk(trk.q)[:, :3, 3]
    assert np.max(np.linalg.norm(pos(with_term) - pos(plain), axis=1)) < 1e-3
    assert np.max(np.abs(with_term.q - plain.q)) > 1e-2


def test_a_null_space_gain_in_the_eval_settings_changes_the_reference_and_bad_gains_are_refused():
    section = {"trajectories": {"wam7": {"circle": {
        "radius": 0.08, "center_angle_deg": 0.0, "yaw_deg": 0.0, "tilt_deg": 0.0, "duration": 1.0, "dt": 0.01}}},
        "suite": {"count": 0}, "dls_null_space_gain": 1.5}
    settings, without = (eval_settings({"eval": {**section, "dls_null_space_gain": gain}}) for gain in (1.5, 0.0))
    eval_plan = plan(WAM, settings)
    assert eval_plan.dls_null_space is not None
    q = WAM.home[None]
    np.testing.assert_allclose(eval_plan.dls_null_space(q), joint_limit_velocity(WAM, 1.5)(q), rtol=0, atol=0)
    assert plan(WAM, without).dls_null_space is None
    # a cached DLS reference made without the term is not reused with it
    assert fingerprint(WAM, settings, 0.01, None) != fingerprint(WAM, without, 0.01, None)
    for bad in (-1.0, "fast", float("inf"), True):
        with pytest.raises(IkpipeError, match=r"eval\.dls_null_space_gain: Input should be .*, got"):
            eval_settings({"eval": {"dls_null_space_gain": bad}})
