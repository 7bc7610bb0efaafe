"""ANFIS (thesis §4.1.2, §5.2.1): membership functions, the hybrid least-squares step, the
premise gradient, MATLAB's step-size rules, exact fits and persistence."""

import numpy as np
import pytest
import skfuzzy

from ikpipe.models import get_family, load_model
from ikpipe.models.anfis import step_size_change, train_system
from ikpipe.models.anfis_system import (ClusterPremise, GridPremise, cluster_premise, design_matrix, genfis1_trimf,
                                        lse_consequents, rule_outputs, trimf, trimf_grad)


def _dense_grid_wbar(x, params, n_mfs):
    """Normalised rule strengths by direct enumeration with skfuzzy.trimf (independent of the code)."""
    mus = [np.stack([skfuzzy.trimf(x[:, i], params[i, m]) for m in range(n_mfs[i])], axis=1)
           for i in range(len(n_mfs))]
    w = np.stack([np.prod([mus[i][:, idx[i]] for i in range(len(n_mfs))], axis=0)
                  for idx in np.ndindex(*n_mfs)], axis=1)
    return w / w.sum(axis=1, keepdims=True)


def _perturbed_grid(rng, n_mfs, scale=0.05):
    params = genfis1_trimf(n_mfs, -np.ones(len(n_mfs)), np.ones(len(n_mfs)))
    for i, m in enumerate(n_mfs):
        params[i, :m] = np.sort(params[i, :m] + rng.uniform(-scale, scale, (m, 3)), axis=1)
    return params


def test_trimf_equals_skfuzzy():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-2, 2, 500), [-1.0, 0.0, 0.5, 1.0]])
    params = np.array([[-1.0, 0.0, 1.0], [-0.5, -0.5, 0.5], [0.0, 0.5, 0.5], [-1.5, 0.2, 1.7]])
    got = trimf(x, params)
    for m, abc in enumerate(params):
        np.testing.assert_allclose(got[:, m], skfuzzy.trimf(x, abc), atol=1e-15)


def test_genfis1_partition_is_evenly_spaced_and_sums_to_one():
    params = genfis1_trimf([9], np.array([-2.27]), np.array([2.27]))[0]
    np.testing.assert_allclose(params[:, 1], np.linspace(-2.27, 2.27, 9))
    np.testing.assert_allclose(params[:, 2] - params[:, 1], 4.54 / 8)
    x = np.linspace(-2.27, 2.27, 101)
    np.testing.assert_allclose(trimf(x, params).sum(axis=1), 1.0, atol=1e-12)


def test_trimf_gradient_matches_finite_differences():
    rng = np.random.default_rng(1)
    params = np.array([[-0.9, 0.1, 0.8], [-0.3, 0.4, 1.2]])
    x = rng.uniform(-1, 1.3, 300)
    grad = trimf_grad(x, params)
    h = 1e-7
    for k in range(3):
        dp = np.zeros_like(params)
        dp[:, k] = h
        fd = (trimf(x, params + dp) - trimf(x, params - dp)) / (2 * h)
        np.testing.assert_allclose(grad[..., k], fd, atol=1e-5)


def test_hybrid_least_squares_step_equals_direct_lstsq():
    rng = np.random.default_rng(2)
    x = rng.uniform(-1, 1, (600, 2))
    y = np.sin(2 * x[:, 0]) * x[:, 1] + 0.1 * rng.normal(size=600)
    n_mfs = [3, 4]
    params = _perturbed_grid(rng, n_mfs)
    premise = GridPremise(params, n_mfs)
    got = lse_consequents(x, y, premise, ridge=0.0)
    a = design_matrix(x, _dense_grid_wbar(x, params, n_mfs))
    want = np.linalg.lstsq(a, y, rcond=None)[0].reshape(premise.n_rules, 3)
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-8)
    # the Gaussian (cluster) premise uses the dense, chunked path
    cl = ClusterPremise(rng.uniform(-1, 1, (5, 2)), rng.uniform(0.3, 0.8, (5, 2)))
    got = lse_consequents(x, y, cl, ridge=0.0)
    z = ((x[:, None, :] - cl.centres[None]) / cl.sigmas[None]) ** 2
    w = np.exp(-0.5 * z.sum(axis=2))
    want = np.linalg.lstsq(design_matrix(x, w / w.sum(1, keepdims=True)), y, rcond=None)[0].reshape(5, 3)
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-8)


@pytest.mark.parametrize("kind", ["grid", "cluster"])
def test_premise_gradient_matches_finite_differences(kind):
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, (200, 2))
    y = np.cos(x[:, 0] + x[:, 1] ** 2)
    if kind == "grid":
        premise = GridPremise(_perturbed_grid(rng, [3, 3], 0.1), [3, 3])
    else:
        premise = ClusterPremise(rng.uniform(-1, 1, (4, 2)), rng.uniform(0.4, 0.9, (4, 2)))
    cons = rng.normal(size=(premise.n_rules, 3))

    def sse(p):
        trial = premise.copy()
        trial.step(p - _params(premise))
        return np.sum((trial.output(x, trial.fire(x), cons) - y) ** 2)

    fired = premise.fire(x)
    e = premise.output(x, fired, cons) - y
    grad = premise.grad(x, fired, e, cons)
    base, h = _params(premise), 1e-6
    flat = np.flatnonzero(np.isfinite(base))
    for j in rng.choice(flat, 12, replace=False):
        dp = np.zeros(base.size)
        dp[j] = h
        fd = (sse(base + dp.reshape(base.shape)) - sse(base - dp.reshape(base.shape))) / (2 * h)
        assert grad.ravel()[j] == pytest.approx(fd, rel=1e-4, abs=1e-6)


def _params(premise):
    return premise.params if isinstance(premise, GridPremise) else np.stack([premise.centres, premise.sigmas])


def test_step_size_rules_follow_matlab_anfis():
    assert step_size_change([5, 4, 3, 2, 1], 0, 0) == 1           # four consecutive reductions
    assert step_size_change([5, 4, 4.5, 3, 3.5, 2][1:], 0, 0) == -1  # down-up-down-up ... ending down
    assert step_size_change([5, 4, 3, 2], 0, 0) == 0              # too few epochs
    assert step_size_change([9, 8, 7, 6, 5, 4, 3], 0, 4) == 0     # increased less than four epochs ago
    assert step_size_change([9, 8, 7, 6, 5, 4, 3, 2, 1], 0, 4) == 1


def test_anfis_fits_bilinear_function_exactly():
    """A 2×2 grid with linear consequents represents a bilinear function exactly (thesis §4.1.2)."""
    rng = np.random.default_rng(4)
    q = rng.uniform([-2.0, 0.5], [2.0, 3.0], (300, 2))
    f = lambda q: np.stack([0.3 + 0.5 * q[:, 0] - 0.2 * q[:, 1] + 0.7 * q[:, 0] * q[:, 1],
                            -1.0 + q[:, 0] * q[:, 1]], axis=1)
    model = get_family("anfis")(n_mfs=2, epochs=3, workers=1).fit(q, f(q))
    q_new = rng.uniform([-2.0, 0.5], [2.0, 3.0], (100, 2))
    assert np.max(np.abs(model.predict(q_new) - f(q_new))) < 1e-8


def test_training_keeps_the_best_epoch_and_reduces_error():
    rng = np.random.default_rng(5)
    x = rng.uniform(-1, 1, (800, 2))
    y = np.tanh(3 * x[:, 0]) * np.sin(2 * x[:, 1])
    premise = GridPremise(genfis1_trimf([4, 4], -np.ones(2), np.ones(2)), [4, 4])
    best, cons, hist = train_system(x, y, premise, epochs=12, step_size=0.05)
    errors = hist["train_rmse"]
    assert errors[hist["best_epoch"]] == min(errors)
    assert min(errors) < errors[0]
    rmse = np.sqrt(np.mean((best.output(x, best.fire(x), cons) - y) ** 2))
    assert rmse == pytest.approx(min(errors), rel=1e-9)


def test_cluster_premise_from_fuzzy_cmeans_trains():
    rng = np.random.default_rng(6)
    x = rng.uniform(-1, 1, (600, 3))
    y = x[:, 0] * x[:, 1] - np.sin(2 * x[:, 2])
    centres, sigmas = cluster_premise(x, y, 8, seed=0)
    assert centres.shape == sigmas.shape == (8, 3) and np.all(sigmas > 0)
    best, cons, hist = train_system(x, y, ClusterPremise(centres, sigmas), epochs=6)
    assert min(hist["train_rmse"]) < 0.2 * np.std(y)


def test_rule_outputs_are_linear_consequents():
    x = np.array([[0.5, -1.0]])
    cons = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, -1.0]])
    np.testing.assert_allclose(rule_outputs(x, cons), [[1.0 * 0.5 - 2.0 + 3.0, -1.0]])


@pytest.mark.parametrize("hyper", [{"n_mfs": [3, 4]}, {"partition": "cluster", "n_rules": 6}])
def test_save_load_predict_identical(tmp_path, hyper):
    rng = np.random.default_rng(7)
    q = rng.uniform(-2, 2, (300, 2))
    y = np.stack([np.sin(q[:, 0]) * q[:, 1], np.cos(q[:, 1]), q[:, 0] ** 2, q[:, 0] - q[:, 1]], axis=1)
    model = get_family("anfis")(epochs=3, workers=1, **hyper).fit(q, y, val=(q[:50], y[:50]))
    model.save(tmp_path / "m")
    loaded = load_model(tmp_path / "m")
    q_new = rng.uniform(-2, 2, (80, 2))
    np.testing.assert_array_equal(loaded.predict(q_new), model.predict(q_new))


def test_parallel_workers_give_the_same_model():
    rng = np.random.default_rng(8)
    q = rng.uniform(-2, 2, (300, 2))
    y = np.stack([np.sin(q[:, 0]) * q[:, 1], np.cos(q[:, 1])], axis=1)
    steps = []
    one = get_family("anfis")(n_mfs=3, epochs=3, workers=1).fit(q, y)
    two = get_family("anfis")(n_mfs=3, epochs=3, workers=2).fit(q, y, callback=lambda s, m: steps.append(m))
    np.testing.assert_array_equal(one.predict(q), two.predict(q))
    assert sorted({m["system"] for m in steps}) == [0, 1] and len(steps) == 6


def test_bad_hyper_parameters_raise_user_errors():
    from ikpipe.errors import IkpipeError

    q, y = np.zeros((10, 3)), np.zeros((10, 6))
    with pytest.raises(IkpipeError, match="partition"):
        get_family("anfis")(partition="scatter").fit(q, y)
    with pytest.raises(IkpipeError, match="max_rules"):
        get_family("anfis")(n_mfs=30, max_rules=1000).fit(np.random.default_rng(0).normal(size=(10, 3)), y)


@pytest.mark.parametrize("hyper", [
    {"n_mfs": [3, 4, 2], "group_columns": [[1], [2]]},
    {"partition": "cluster", "n_rules": 5, "features": "sincos", "base_rotation": True},
])
def test_c_export_reproduces_predict(tmp_path, hyper):
    from ikpipe.export import export_model
    from ikpipe.kinematics import load_robot

    robot = load_robot("planar3r")
    q = robot.lower + np.random.default_rng(9).random((400, 3)) * (robot.upper - robot.lower)
    model = get_family("anfis")(epochs=3, workers=1, **hyper).fit(q, robot.dls(q, 0.01).reshape(400, -1),
                                                                  robot=robot)
    report = export_model(model, robot, ["c"], tmp_path)["c"]
    assert all(ch["configurations"] >= 1000 and ch["max_relative_error"] <= 1e-12 for ch in report["checks"])


def test_clustered_systems_predict_together_as_the_sugeno_formula_per_system():
    rng = np.random.default_rng(11)
    q = rng.uniform(-2, 2, (400, 2))
    y = np.stack([np.sin(q[:, 0]) * q[:, 1], np.cos(q[:, 1]), q[:, 0] - q[:, 1], q[:, 0] ** 2], axis=1)
    model = get_family("anfis")(partition="cluster", n_rules=4, epochs=2, workers=1).fit(q, y)
    state = model._prepared[0]
    x = rng.uniform(-2, 2, (50, 2))
    got = model._predict_core(state, x)
    # first-order Sugeno per system, written out: w_r = Π_i exp(−(x_i − c_ri)²/(2σ_ri²)), output Σ w̄_r (p_r·x + b_r)
    for s, (c, sig, cons) in enumerate(zip(state["centres"], state["sigmas"], state["consequents"])):
        w = np.exp(-0.5 * (((x[:, None, :] - c[None]) / sig[None]) ** 2).sum(axis=2))
        f = x @ cons[:, :-1].T + cons[:, -1]
        np.testing.assert_allclose(got[:, s], (w * f).sum(axis=1) / w.sum(axis=1), rtol=1e-10, atol=1e-12)
