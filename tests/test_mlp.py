"""The MLP family and its trainers (thesis §4.2.2 eq. 4.4, §6.3.1): LM maths against
independent computations (lstsq, finite differences, a plain matmul)."""

import numpy as np
import pytest

from ikpipe.errors import IkpipeError
from ikpipe.kinematics import load_robot
from ikpipe.models import load_model
from ikpipe.models import train_adam
from ikpipe.models import train_lm as T
from ikpipe.models.mlp import MLP


class LinearProblem:
    """r(θ) = Aθ − b: SSE minimiser is lstsq(A, b); J = A."""

    def __init__(self, a, b, chunk):
        self.a, self.b, self.chunk = a, b, chunk
        self.n_errors = len(b)

    def terms(self, theta):
        return T.accumulate_gauss_newton(lambda sl: (self.a[sl], self.a[sl] @ theta - self.b[sl]),
                                         len(self.b), self.chunk, self.a.shape[1])

    def sse(self, theta):
        r = self.a @ theta - self.b
        return float(r @ r)


def test_one_lm_step_with_vanishing_mu_lands_on_the_lstsq_solution():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(300, 12)), rng.normal(size=300)
    res = T.levenberg_marquardt(np.zeros(12), LinearProblem(a, b, 64), T.LMOptions(epochs=1, mu=1e-14))
    assert res.epochs == 1
    np.testing.assert_allclose(res.theta, np.linalg.lstsq(a, b, rcond=None)[0], rtol=0, atol=1e-10)


@pytest.mark.parametrize("sizes", [[3, 7, 5, 4], [2, 6, 1], [4, 5, 3, 6, 2], [3, 4]])
def test_chunked_jtj_equals_unchunked(sizes):
    """Both routes, chunked, against Jᵀ J of the whole explicit Jacobian in one matmul."""
    rng = np.random.default_rng(2)
    w, b = T.nguyen_widrow(sizes, rng)
    x, t = rng.uniform(-1, 1, (101, sizes[0])), rng.uniform(-1, 1, (101, sizes[-1]))
    y, jac = T.network_jacobian(w, b, x)
    r = (y - t).ravel()
    full_jtj, full_jtr = jac.T @ jac, jac.T @ r
    scale, gscale = np.abs(full_jtj).max(), np.abs(full_jtr).max()

    def explicit(sl):
        ys, js = T.network_jacobian(w, b, x[sl])
        return js, (ys - t[sl]).ravel()

    for chunk_samples in (1, 9, 101):
        routes = {"structured": T.NetworkProblem(sizes, x, t, 4 * chunk_samples).terms(T.pack(w, b)),
                  "explicit": T.accumulate_gauss_newton(explicit, 101, chunk_samples, T.n_params(sizes))}
        for jtj, jtr, sse in routes.values():
            np.testing.assert_allclose(T.symmetric_from_upper(jtj), full_jtj, rtol=0, atol=1e-12 * scale)
            np.testing.assert_allclose(jtr, full_jtr, rtol=0, atol=1e-12 * gscale)
            assert sse == pytest.approx(float(r @ r), rel=1e-12)


@pytest.mark.parametrize("sizes", [[3, 7, 5, 4], [2, 6, 1], [3, 4]])
def test_gauss_newton_terms_with_an_output_map_are_those_of_the_mapped_jacobian(sizes):
    """Residual L_n(net(x_n) − t_n): JᵀJ, Jᵀr and SSE against the explicit Jacobian's rows of
    each sample multiplied by its L_n (K' = K + 2 rows, so L is not square)."""
    rng = np.random.default_rng(5)
    w, b = T.nguyen_widrow(sizes, rng)
    n, k = 57, sizes[-1]
    x, t = rng.uniform(-1, 1, (n, sizes[0])), rng.uniform(-1, 1, (n, k))
    maps = rng.normal(size=(n, k + 2, k))
    y, jac = T.network_jacobian(w, b, x)
    mapped = np.einsum("nik,nkp->nip", maps, jac.reshape(n, k, -1)).reshape(n * (k + 2), -1)
    r = np.einsum("nik,nk->ni", maps, y - t).ravel()
    want_jtj, want_jtr = mapped.T @ mapped, mapped.T @ r
    for chunk_samples in (1, 8, n):
        jtj, jtr, sse = T.network_gauss_newton(w, b, x, t, chunk_samples, maps)
        np.testing.assert_allclose(T.symmetric_from_upper(jtj), want_jtj, rtol=0, atol=1e-12 * np.abs(want_jtj).max())
        np.testing.assert_allclose(jtr, want_jtr, rtol=0, atol=1e-12 * np.abs(want_jtr).max())
        assert sse == pytest.approx(float(r @ r), rel=1e-12)
    assert T.sse_of(T.pack(w, b), sizes, x, t, maps) == pytest.approx(float(r @ r), rel=1e-12)


def test_one_lm_step_on_a_linear_network_with_an_output_map_lands_on_the_weighted_lstsq_solution():
    """No hidden layer: net(x) = Wx + b is linear in θ = [vec W, b], so one Gauss–Newton step
    minimises Σ‖L_n(Wx_n + b − t_n)‖², the least squares of the rows L_n·[I_K ⊗ x_nᵀ, I_K]."""
    rng = np.random.default_rng(6)
    n, n_in, k = 200, 3, 2
    x, t = rng.uniform(-1, 1, (n, n_in)), rng.normal(size=(n, k))
    maps = rng.normal(size=(n, k, k))
    rows = np.stack([np.hstack([np.kron(np.eye(k), xi[None, :]), np.eye(k)]) for xi in x])   # (n, K, P)
    a = np.einsum("nik,nkp->nip", maps, rows).reshape(n * k, -1)
    want = np.linalg.lstsq(a, np.einsum("nik,nk->ni", maps, t).ravel(), rcond=None)[0]
    problem = T.NetworkProblem([n_in, k], x, t, output_map=maps)
    res = T.levenberg_marquardt(np.zeros(len(want)), problem, T.LMOptions(epochs=1, mu=1e-14))
    np.testing.assert_allclose(res.theta, want, rtol=0, atol=1e-9)


def test_analytic_network_jacobian_equals_central_differences():
    rng = np.random.default_rng(3)
    sizes = [4, 6, 5, 3]
    w, b = T.nguyen_widrow(sizes, rng)
    x = rng.uniform(-1, 1, (9, 4))
    theta = T.pack(w, b)
    _, jac = T.network_jacobian(w, b, x)
    eps, fd = 1e-6, np.empty_like(jac)
    for i in range(len(theta)):
        tp, tm = theta.copy(), theta.copy()
        tp[i] += eps
        tm[i] -= eps
        fd[:, i] = (T.forward(*T.unpack(tp, sizes), x)[0] - T.forward(*T.unpack(tm, sizes), x)[0]).ravel() / (2 * eps)
    np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-8)


def test_nguyen_widrow_rows_have_the_matlab_magnitude_and_are_seeded():
    sizes = [3, 30, 30, 6]
    w1, b1 = T.nguyen_widrow(sizes, np.random.default_rng(7))
    w2, _ = T.nguyen_widrow(sizes, np.random.default_rng(7))
    assert all(np.array_equal(p, q) for p, q in zip(w1, w2))
    # initnw: |row| = 0.7·S^(1/R), times 2 for tansig's active range [-2, 2]
    np.testing.assert_allclose(np.linalg.norm(w1[0], axis=1), 2 * 0.7 * 30 ** (1 / 3), rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(w1[1], axis=1), 2 * 0.7 * 30 ** (1 / 30), rtol=1e-12)
    assert np.abs(b1[0]).max() == pytest.approx(2 * 0.7 * 30 ** (1 / 3))


def test_best_validation_weights_are_returned_when_validation_error_rises():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(200, 5))
    b = a @ rng.normal(size=5) + 0.1 * rng.normal(size=200)
    # validation prefers half the lstsq solution: the LM path from 0 passes near it, then moves away
    target = 0.5 * np.linalg.lstsq(a, b, rcond=None)[0]

    def score(theta):
        return float(np.sum((theta - target) ** 2))

    seen = []

    def val_sse(theta):
        seen.append(theta.copy())
        return score(theta)

    res = T.levenberg_marquardt(np.zeros(5), LinearProblem(a, b, 50),
                                T.LMOptions(epochs=100, mu=1e3, mu_dec=0.5, max_fail=3),
                                val_sse=val_sse, n_val=1)
    assert res.stop_reason == "max_fail"
    scores = [score(th) for th in seen]          # epoch 0 (start) .. last epoch
    best = int(np.argmin(scores))
    assert 0 < res.best_epoch == best == res.epochs - 3
    np.testing.assert_array_equal(res.theta, seen[best])
    assert res.val_mse == pytest.approx(min(scores))
    assert res.train_mse == pytest.approx(np.sum((a @ seen[best] - b) ** 2) / 200)


def test_on_best_sees_every_new_best_validation_and_max_time_uses_the_given_clock():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(200, 5))
    b = a @ rng.normal(size=5) + 0.1 * rng.normal(size=200)
    target = 0.5 * np.linalg.lstsq(a, b, rcond=None)[0]
    ticks = iter(range(10**6))            # a clock that advances one "second" per reading
    bests = []
    res = T.levenberg_marquardt(np.zeros(5), LinearProblem(a, b, 50),
                                T.LMOptions(epochs=100, mu=1e3, mu_dec=0.5, max_fail=10**6, max_time=12,
                                            clock=lambda: float(next(ticks))),
                                val_sse=lambda th: float(np.sum((th - target) ** 2)), n_val=1,
                                on_best=lambda epoch, th: bests.append((epoch, th.copy())))
    assert res.stop_reason == "max_time"
    assert res.epochs == 6                # start + 2 readings per epoch (check, metrics) reach 12
    assert bests[0][0] == 0 and [e for e, _ in bests] == sorted({e for e, _ in bests})
    assert bests[-1][0] == res.best_epoch
    np.testing.assert_array_equal(bests[-1][1], res.theta)
    scores = [float(np.sum((th - target) ** 2)) for _, th in bests]
    assert all(later < earlier for earlier, later in zip(scores, scores[1:]))

    x = rng.uniform(-1, 1, (64, 2))
    t = np.sin(x[:, :1] * 2)
    w, bias = T.nguyen_widrow([2, 6, 1], np.random.default_rng(0))
    adam_bests = []
    res = train_adam.train_adam(w, bias, x, t, train_adam.AdamOptions(epochs=30, batch_size=16, max_fail=10**6),
                                val=(x, t), on_best=lambda epoch, th: adam_bests.append((epoch, th.copy())))
    assert adam_bests[-1][0] == res.best_epoch
    np.testing.assert_array_equal(adam_bests[-1][1], res.theta)


def test_bayesian_regularisation_gamma_alpha_beta_follow_foresee_hagan():
    rng = np.random.default_rng(5)
    x = rng.uniform(-1, 1, (200, 2))
    t = np.sin(2 * x[:, :1]) * x[:, 1:] + 0.05 * rng.normal(size=(200, 1))
    sizes = [2, 12, 1]
    problem = T.NetworkProblem(sizes, x, t)
    res = T.levenberg_marquardt(T.pack(*T.nguyen_widrow(sizes, rng)), problem,
                                T.LMOptions(epochs=40, mu=5e-3, bayes=True))
    p = T.n_params(sizes)
    assert 0 < res.gamma < p
    # γ = P − α tr((βJᵀJ + αI)⁻¹) with the previous α, β, then α = γ/(2 E_W), β = (n − γ)/(2 E_D)
    prev, last = res.history[-2], res.history[-1]
    jtj, _, sse = problem.terms(res.theta)
    h = prev["beta"] * T.symmetric_from_upper(jtj) + prev["alpha"] * np.eye(p)
    gamma = p - prev["alpha"] * np.trace(np.linalg.inv(h))
    assert res.gamma == pytest.approx(gamma, rel=1e-9)
    assert last["alpha"] == pytest.approx(gamma / (2 * res.theta @ res.theta), rel=1e-9)
    assert last["beta"] == pytest.approx((t.size - gamma) / (2 * sse), rel=1e-9)
    assert res.train_mse < 0.2 * np.var(t)


def test_trace_inverse_matches_numpy():
    rng = np.random.default_rng(6)
    m = rng.normal(size=(20, 8))
    jtj = m.T @ m
    assert T.trace_inverse(np.asfortranarray(np.triu(jtj)), 0.3) == pytest.approx(
        np.trace(np.linalg.inv(jtj + 0.3 * np.eye(8))), rel=1e-12)


@pytest.fixture(scope="module")
def planar_data():
    robot = load_robot("planar3r")
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.lower, robot.upper, (600, 3))
    return robot, q, robot.dls(q, 0.1).reshape(600, -1)


@pytest.mark.parametrize("trainer", ["lm", "br", "adam"])
def test_every_trainer_reduces_the_error_below_the_label_variance(planar_data, trainer):
    robot, q, y = planar_data
    # first-order Adam gets far fewer effective iterations in the same test time: a looser bound
    fast = {"lm": {"epochs": 30}, "br": {"epochs": 30}, "adam": {"epochs": 150, "lr": 1e-2, "batch_size": 64}}
    bound = {"lm": 0.2, "br": 0.2, "adam": 0.6}
    model = MLP(hidden=[10, 10], trainer=trainer, seed=1, **fast[trainer])
    model.fit(q[:500], y[:500], val=(q[500:], y[500:]), robot=robot)
    err = model.predict(q[500:]) - y[500:]
    assert np.mean(err ** 2) < bound[trainer] * np.mean(np.var(y[500:], axis=0))
    net = model.networks_[0]
    assert [w.shape for w in net["weights"]] == [(10, 3), (10, 10), (6, 10)]
    assert net["outputs"] == list(range(6))


def test_networks_follow_the_export_layout(planar_data):
    """predict = mapminmax⁻¹(net(mapminmax(x))) scattered by outputs, recomputed by hand."""
    robot, q, y = planar_data
    model = MLP(hidden=[5], epochs=3, group_columns=[[2], [1]], features="sincos").fit(q, y, robot=robot)
    out = np.zeros_like(y)
    x = model.input_features(q)
    assert x.shape == (len(q), 6)
    for net in model.networks_:
        h = 2 * (x - net["x_min"]) / (net["x_max"] - net["x_min"]) - 1
        for w, b in zip(net["weights"][:-1], net["biases"][:-1]):
            h = np.tanh(h @ w.T + b)
        yn = h @ net["weights"][-1].T + net["biases"][-1]
        out[:, net["outputs"]] = (yn + 1) * (net["y_max"] - net["y_min"]) / 2 + net["y_min"]
    np.testing.assert_array_equal(out, model.predict(q))
    assert [net["outputs"] for net in model.networks_] == [[1, 3, 5], [0, 2, 4]]


def test_save_load_predict_identical(planar_data, tmp_path):
    robot, q, y = planar_data
    model = MLP(hidden=[6, 4], epochs=5, base_rotation=True).fit(q, y, robot=robot, dataset_hash="abc")
    model.save(tmp_path / "m")
    back = load_model(tmp_path / "m")
    assert isinstance(back, MLP) and back.dataset_hash_ == "abc" and back.robot_name_ == "planar3r"
    np.testing.assert_array_equal(back.predict(q), model.predict(q))
    assert all(np.array_equal(a, b) for a, b in zip(back.networks_[0]["weights"], model.networks_[0]["weights"]))


def test_training_is_reproducible_for_a_seed(planar_data):
    robot, q, y = planar_data
    a = MLP(hidden=[5], epochs=4, seed=3).fit(q, y, robot=robot).predict(q)
    b = MLP(hidden=[5], epochs=4, seed=3).fit(q, y, robot=robot).predict(q)
    c = MLP(hidden=[5], epochs=4, seed=4).fit(q, y, robot=robot).predict(q)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_group_networks_fitted_side_by_side_equal_networks_fitted_one_by_one(planar_data):
    robot, q, y = planar_data
    columns = [[1], [2]]
    steps = []
    two = MLP(hidden=[6], epochs=5, group_columns=columns, workers=2, seed=3).fit(
        q, y, robot=robot, callback=lambda step, metrics: steps.append(metrics["group"]))
    one = MLP(hidden=[6], epochs=5, group_columns=columns, workers=1, seed=3).fit(q, y, robot=robot)
    np.testing.assert_array_equal(two.predict(q), one.predict(q))
    assert sorted(set(steps)) == [0, 1] and len(steps) == sum(i["epochs"] for i in two.fit_info_)
    # the independent computation: each group's elements learnt alone, by a one-network model with that
    # group's seed in this process (its BLAS threads: equal to rounding)
    for g, outputs in enumerate(two.groups_):
        alone = MLP(hidden=[6], epochs=5, seed=3 + g).fit(q, y[:, outputs])
        np.testing.assert_allclose(two.predict(q)[:, outputs], alone.predict(q), rtol=1e-7, atol=1e-9)


def test_titan_appendix_e_architecture_has_10260_weights_and_450_biases():
    robot = load_robot("titan2")
    q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (40, 6))
    model = MLP(hidden=[[18, 18, 18]] + [[30, 30, 30, 30]] * 3, group_columns=[[1, 2, 3], [4], [5], [6]],
                epochs=1, drop_invariant_inputs=False).fit(q, robot.dls(q, 0.1).reshape(40, -1), robot=robot)
    assert sum(w.size for net in model.networks_ for w in net["weights"]) == 10260
    assert sum(b.size for net in model.networks_ for b in net["biases"]) == 450


HIDDEN = r"mlp: hidden: must be a non-empty list of positive layer sizes \(or one such list per output group\)"


@pytest.mark.parametrize("hyper, message", [
    ({"hidden": []}, HIDDEN + r", got \[\]"), ({"hidden": [10, 0]}, HIDDEN + r", got \[10, 0\]"),
    ({"hidden": "30"}, HIDDEN + ", got '30'"), ({"epochs": 0}, "mlp: epochs: Input should be greater than or equal to 1, got 0"),
    ({"hidden": [[3], [3]]}, "mlp: hidden gives 2 layer lists but there are 1 output groups"),
    ({"hidden": [[3], []]}, HIDDEN + r", got \[\[3\], \[\]\]"),
    ({"trainer": "sgd"}, "mlp: trainer: Input should be 'lm', 'br' or 'adam', got 'sgd'"),
    ({"mu": -1.0}, r"mlp: mu: Input should be greater than 0, got -1\.0"), ({"mu_inc": 0.5}, "mlp: need mu_dec < 1 < mu_inc"),
    ({"loss": "mae"}, "mlp: loss: Input should be 'mse' or 'dls_cost', got 'mae'"),
    ({"loss": "dls_cost", "trainer": "adam"}, "mlp: loss dls_cost needs trainer lm or br"),
    ({"workers": 0}, "mlp: workers: Input should be greater than or equal to 1, got 0")])
def test_invalid_hyper_parameters_raise(planar_data, hyper, message):
    robot, q, y = planar_data
    with pytest.raises(IkpipeError, match=message):
        MLP(**hyper).fit(q, y, robot=robot)


def test_dls_cost_loss_needs_the_labels_damping(planar_data):
    robot, q, y = planar_data
    with pytest.raises(IkpipeError, match="loss dls_cost needs the robot and the labels' damping"):
        MLP(loss="dls_cost", epochs=1).fit(q, y, robot=robot)


def test_dls_cost_loss_lowers_the_excess_dls_cost_the_mse_fit_leaves(planar_data):
    """Fitted on the same data and budget, the network trained on the DLS cost adds less to the
    cost ‖ẋ − Jθ̇‖² + λ²‖θ̇‖² (eq. 2.20, summed over unit ẋ along each task row) on fresh
    configurations than the MSE network; the excess is computed from J and λ directly."""
    robot, q, y = planar_data
    damping = 0.1
    hyper = {"hidden": [8], "epochs": 40, "group_columns": "each", "max_fail": 40}
    fresh = np.random.default_rng(9).uniform(robot.lower, robot.upper, (400, 3))
    jac = robot.jacobian(fresh)

    def excess(model):
        err = model.predict_pinv(fresh) - robot.dls(fresh, damping)      # (N, dof, task)
        return float(np.sum(np.einsum("nkj,njc->nkc", jac, err) ** 2) + damping ** 2 * np.sum(err ** 2))

    mse = MLP(**hyper).fit(q, y, robot=robot, damping=damping)
    cost = MLP(**hyper, loss="dls_cost").fit(q, y, robot=robot, damping=damping)
    assert excess(cost) < 0.7 * excess(mse)

