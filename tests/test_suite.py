"""Generalisation suite: random smooth closed paths in the working region, kept by a DLS-only rule,
tracked in lockstep; checked against finite differences, closed-form FK and single-path tracking."""


import numpy as np
import pytest

from conftest import trajectories
from ikpipe.errors import IkpipeError
from ikpipe.evaluation import DLSReference, evaluate, plan
from ikpipe.evaluation.suite import candidate, select_paths
from ikpipe.evaluation.rollout import dls_predictor, track
from ikpipe.evaluation.trajectories import reach
from ikpipe.kinematics import load_robot, singular_values
from ikpipe.params import eval_settings
from ikpipe.settings import SuiteSpec
from ikpipe.region import full_region, region_from_spec

PLANAR = load_robot("planar3r")
TITAN = load_robot("titan2")
PLANAR_REGION = region_from_spec(PLANAR, {"joints_deg": [None, [0, 130], [0, 130]], "radius": 0.8})
SMALL = {"count": 6, "duration": 2.0}


def spec_for(robot, **over):
    return eval_settings({"eval": {"suite": {**SMALL, **over}}}).suite.for_robot(robot.name)


def planar_fk(q):
    """Eq. 5.1 written out (three 1 m links): q (K, 3) → TCP (K, 2)."""
    c = np.cumsum(q, axis=1)
    return np.stack([np.cos(c).sum(axis=1), np.sin(c).sum(axis=1)], axis=1)


def central_difference(x, dt):
    return (x[2:] - x[:-2]) / (2 * dt)


def test_defaults_by_robot_overrides_and_disabling():
    planar, titan = (eval_settings({}).suite.for_robot(r.name) for r in (PLANAR, TITAN))
    assert planar == titan and isinstance(planar, SuiteSpec)      # the defaults are no robot's
    assert (planar.count, planar.seed, planar.duration, planar.dt, planar.amplitude, planar.speed) == (
        24, 0, 10.0, 0.01, 0.3, 0.3)
    section = {"suite": {"amplitude": 1.0, "speed": 1.0, "by_robot": {"titan2": {"speed": 2.0, "dt": 0.005}}}}
    settings = eval_settings({"eval": section})
    over, other = settings.suite.for_robot("titan2"), settings.suite.for_robot("planar3r")
    assert (over.amplitude, over.speed, over.dt) == (1.0, 2.0, 0.005)        # by_robot wins over the shared keys
    assert (other.amplitude, other.speed, other.dt) == (1.0, 1.0, 0.01)
    assert eval_settings({"eval": {"suite": None}}).suite is None
    assert spec_for(PLANAR, count=0) is None


@pytest.mark.parametrize("over, message", [
    ({"colour": 1}, r"eval\.suite\.colour: unknown key; the keys are count, seed, .*, by_robot, got 1"),
    ({"count": -1}, r"eval\.suite\.count: .*greater than or equal to 0, got -1"),
    ({"count": 2.0}, r"eval\.suite\.count: .*valid integer, got 2\.0"),
    ({"harmonics": 0}, r"eval\.suite\.harmonics: .*greater than or equal to 1, got 0"),
    ({"by_robot": {"planar3r": {"amplitude": 0.0}}}, r"eval\.suite\.by_robot\.planar3r\.amplitude: .*greater than 0"),
    ({"by_robot": {"planar3r": {"colour": 0.0}}}, r"by_robot\.planar3r\.colour: unknown key; the keys are count,"),
    ({"by_robot": {"planar3r": 3}}, r"eval\.suite\.by_robot\.planar3r: must be a mapping, got 3"),
    ({"min_sigma": -1.0}, r"eval\.suite\.min_sigma: .*greater than or equal to 0"),
    ({"duration": 0.01}, r"eval\.suite: duration 0\.01 s holds fewer than 2 steps of dt = 0\.01 s$"),
])
def test_bad_suite_params_are_refused(over, message):
    with pytest.raises(IkpipeError, match=message):
        spec_for(PLANAR, **over)


@pytest.mark.parametrize("robot, region", [(PLANAR, PLANAR_REGION), (TITAN, full_region(TITAN))])
def test_a_candidate_is_a_closed_smooth_bounded_path_from_an_inside_start(robot, region):
    spec = spec_for(robot)
    for index in range(3):
        traj = candidate(robot, spec, region, index)
        n_lin = sum(1 for i in robot.task_index if i < 3)
        pose0 = robot.fk(traj.q0)[0]
        assert region.status(robot, traj.q0)[0] == 0
        assert singular_values(robot.jacobian(traj.q0))[0, -1] >= spec.min_sigma
        np.testing.assert_allclose(traj.x_d[0, :n_lin], pose0[robot.task_index[:n_lin], 3], atol=1e-12)
        np.testing.assert_allclose(traj.x_d[-1], traj.x_d[0], atol=1e-9)        # closed
        np.testing.assert_allclose(traj.xdot_d[[0, -1]], 0.0, atol=1e-12)       # starts and ends at rest
        offset = np.linalg.norm(traj.x_d[:, :n_lin] - traj.x_d[0, :n_lin], axis=1).max()
        speed = np.linalg.norm(traj.xdot_d[:, :n_lin], axis=1).max()
        assert offset <= spec.amplitude * (1 + 1e-12) and speed <= spec.speed * (1 + 1e-12)
        assert max(offset / spec.amplitude, speed / spec.speed) == pytest.approx(1.0, rel=1e-9)
        fine = candidate(robot, spec.model_copy(update={"dt": spec.dt / 20}), region, index)   # same draws, finer steps
        rate = central_difference(fine.x_d[:, :n_lin], fine.dt)
        np.testing.assert_allclose(rate, fine.xdot_d[1:-1, :n_lin], atol=1e-5 * spec.speed)
        assert traj.steps == round(spec.duration / spec.dt) + 1 and traj.dt == spec.dt
        if n_lin < robot.task_dim:                                             # orientation held
            np.testing.assert_allclose(traj.xdot_d[:, n_lin:], 0.0)
            np.testing.assert_allclose(traj.R_d, np.broadcast_to(pose0[:3, :3], traj.R_d.shape), atol=1e-15)
    again = candidate(robot, spec, region, 1)
    np.testing.assert_array_equal(again.x_d, candidate(robot, spec, region, 1).x_d)
    other = candidate(robot, spec.model_copy(update={"seed": 1}), region, 1)
    assert not np.allclose(other.q0, again.q0)


def test_planar_candidates_move_in_the_plane_only():
    traj = candidate(PLANAR, spec_for(PLANAR), PLANAR_REGION, 0)
    assert traj.x_d.shape[1] == 2 and traj.R_d is None


@pytest.mark.parametrize("region", [PLANAR_REGION, None])
def test_paths_are_kept_by_the_dls_open_loop_rule_alone(region):
    spec = spec_for(PLANAR)
    paths, tracks, dropped, _ = select_paths(PLANAR, spec, region, 0.01)
    box = full_region(PLANAR) if region is None else region
    dls = dls_predictor(PLANAR, 0.01)
    kept, failed = [], 0
    for index in range(spec.tries * spec.count):                          # the rule, path by path
        if len(kept) == spec.count:
            break
        cand = candidate(PLANAR, spec, box, index)
        trk = track(PLANAR, dls, cand)
        inside = np.all(box.status(PLANAR, trk.q) == 0)
        in_reach = np.linalg.norm(cand.x_d, axis=1).max() <= reach(PLANAR)
        if trk.clamps == 0 and inside and in_reach:
            kept.append(cand.name)
        else:
            failed += 1
    assert [p.name for p in paths] == kept and dropped == failed
    assert len(paths) == spec.count
    for path, trk in zip(paths, tracks):
        assert trk.clamps == 0 and np.all(box.status(PLANAR, trk.q) == 0)
        np.testing.assert_allclose(trk.q, track(PLANAR, dls, path).q, rtol=0, atol=1e-12)


def test_the_region_drops_paths_the_whole_box_keeps():
    spec = spec_for(PLANAR)
    _, _, in_region, _ = select_paths(PLANAR, spec, PLANAR_REGION, 0.01)
    _, _, whole, _ = select_paths(PLANAR, spec, None, 0.01)
    assert in_region > whole


def test_suite_metrics_equal_single_path_tracking_and_closed_form_fk():
    settings = eval_settings({"eval": {"trajectories": trajectories({"planar3r": {"circle": {"duration": 0.5},
                                                                                  "rectangle": None}}),
                                       "suite": SMALL}})
    spec = settings.suite.for_robot(PLANAR.name)
    exact = dls_predictor(PLANAR, 0.01)
    calls = []

    def model(q):
        calls.append(q.shape)
        return exact(q) * 1.02
    threshold = PLANAR.home[0]

    def status(q):
        return (q[:, 0] > threshold).astype(np.int64)
    out, results = evaluate(model, plan(PLANAR, settings), DLSReference(PLANAR, 0.01, PLANAR_REGION), timing=False, region_status=status)
    paths, _, dropped, _ = select_paths(PLANAR, spec, PLANAR_REGION, 0.01)
    assert out["suite.paths"] == len(paths) == 6 and out["suite.dropped"] == dropped
    # lockstep: the circle and the six paths in both modes advance together, one call per step; the
    # circle (0.5 s) leaves the batch after its last step
    circle_steps, steps = results[0].traj.steps, paths[0].steps
    assert circle_steps < steps
    assert calls == [(14, 3)] * circle_steps + [(12, 3)] * (steps - circle_steps)
    for mode in ("open", "closed"):
        errs, ref_errs, outside, clamps = [], [], 0, 0
        for path in paths:
            trk = track(PLANAR, lambda q: exact(q) * 1.02, path, mode=mode, gain=10.0)
            ref = track(PLANAR, exact, path, mode=mode, gain=10.0)
            errs.append(np.linalg.norm(planar_fk(trk.q) - path.x_d, axis=1).max())
            ref_errs.append(np.linalg.norm(planar_fk(ref.q) - path.x_d, axis=1).max())
            outside += int(np.count_nonzero(trk.q[:, 0] > threshold))
            clamps += trk.clamps
        for name, values in (("pos_err_max", errs), ("dls_pos_err_max", ref_errs)):
            assert out[f"suite.{mode}.{name}_median"] == pytest.approx(np.median(values), rel=1e-9)
            assert out[f"suite.{mode}.{name}_p95"] == pytest.approx(np.percentile(values, 95), rel=1e-9)
            assert out[f"suite.{mode}.{name}_max"] == pytest.approx(max(values), rel=1e-9)
        assert out[f"suite.{mode}.pos_err_max_p95_ratio"] == pytest.approx(
            np.percentile(errs, 95) / np.percentile(ref_errs, 95), rel=1e-9)
        assert out[f"suite.{mode}.outside_steps"] == outside > 0
        assert out[f"suite.{mode}.clamps"] == clamps


def test_every_family_and_the_dls_see_the_same_paths():
    settings = eval_settings({"eval": {"trajectories": trajectories({"planar3r": {"circle": {"duration": 0.5}, "rectangle": None}}),
                                       "suite": SMALL, "modes": ["open"]}})
    exact = dls_predictor(PLANAR, 0.01)
    ref, _ = evaluate(None, plan(PLANAR, settings), DLSReference(PLANAR, 0.01, PLANAR_REGION), timing=False)
    bad, _ = evaluate(lambda q: exact(q) * 1.3, plan(PLANAR, settings), DLSReference(PLANAR, 0.01, PLANAR_REGION), timing=False)
    assert (ref["suite.paths"], ref["suite.dropped"]) == (bad["suite.paths"], bad["suite.dropped"])
    assert ref["suite.open.dls_pos_err_max_p95"] == bad["suite.open.dls_pos_err_max_p95"]
    assert ref["suite.open.pos_err_max_p95_ratio"] == 1.0 < bad["suite.open.pos_err_max_p95_ratio"]
    assert set(ref) == set(bad) and not any(k.startswith("suite.closed") for k in ref)


def test_a_region_without_room_for_a_start_is_refused():
    tiny = region_from_spec(PLANAR, {"radius": 0.8, "min_sigma": 10.0})
    with pytest.raises(IkpipeError, match="no start configuration"):
        select_paths(PLANAR, spec_for(PLANAR), tiny, 0.01)
