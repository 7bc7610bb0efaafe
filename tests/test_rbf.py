"""RBF family (thesis §4.2.3, §6.3.2): exact newrbe design, incremental newrb (OLS), spread search."""

import math

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from ikpipe.errors import IkpipeError
from ikpipe.models import get_family, load_model
from ikpipe.models import kernels
from ikpipe.models.kernels import IllConditionedError, kernel_b
from ikpipe.models.rbf import exact_design, ols_design


def direct_kernel(x, c, spread):
    """newrbe's hidden layer written out: radbas(dist · b), b = sqrt(-log(0.5))/spread."""
    return np.exp(-(cdist(x, c) * (math.sqrt(-math.log(0.5)) / spread)) ** 2)


def smooth_targets(q):
    """(N, 4) smooth test function of (N, 2) inputs: dof 2, 'task' 2."""
    return np.column_stack([np.sin(2 * q[:, 0]) * q[:, 1], np.cos(q[:, 1]), q[:, 0] ** 2 - q[:, 1], np.exp(-q[:, 0])])


@pytest.fixture
def data():
    rng = np.random.default_rng(3)
    q = rng.uniform(-1, 1, (150, 2))
    qv = rng.uniform(-1, 1, (80, 2))
    return q, smooth_targets(q), qv, smooth_targets(qv)


def test_kernel_is_half_at_distance_spread():
    x, c = np.array([[0.0, 0.0]]), np.array([[0.3, 0.4]])   # distance 0.5
    a = kernels.gaussian(x, c, kernel_b(0.5))
    assert a[0, 0] == pytest.approx(0.5, rel=1e-12)
    assert kernel_b(1.0) == pytest.approx(0.8326, abs=1e-4)


def test_squared_distances_are_the_per_dimension_sums_the_c_export_computes():
    rng = np.random.default_rng(5)
    x, c = rng.uniform(-2, 2, (7, 5)), rng.uniform(-2, 2, (11, 5))
    expected = np.zeros((7, 11))
    for i in range(7):
        for j in range(11):
            total = 0.0
            for k in range(5):          # in dimension order, one rounding per operation, as in C
                d = float(x[i, k]) - float(c[j, k])
                total = total + d * d
            expected[i, j] = total
    np.testing.assert_array_equal(kernels.sq_distances(x, c), expected)
    assert np.all(np.diag(kernels.sq_distances(x, x)) == 0.0)


def test_exact_design_reproduces_training_targets(data):
    q, y, qv, _ = data
    model = get_family("rbf")(spread=0.15).fit(q, y)
    assert np.abs(model.predict(q) - y).max() < 1e-8
    info = model.fit_info_[0]
    assert info["neurons"] == len(q) and info["condition"] < 1e8


def test_exact_design_equals_saddle_point_solution(data):
    """Weights and bias solve [[A, 1], [1ᵀ, 0]]·[W; bias] = [Y; 0] (solved densely here)."""
    q, y, qv, _ = data
    spread = 0.15
    a = direct_kernel(q, q, spread)
    n = len(q)
    big = np.zeros((n + 1, n + 1))
    big[:n, :n], big[:n, n], big[n, :n] = a, 1.0, 1.0
    sol = np.linalg.solve(big, np.vstack([y, np.zeros((1, y.shape[1]))]))
    weights, bias, _ = exact_design(q, y, kernel_b(spread))
    np.testing.assert_allclose(weights, sol[:n], atol=1e-8 * np.abs(sol[:n]).max())
    np.testing.assert_allclose(bias, sol[n], atol=1e-9)
    expected = direct_kernel(qv, q, spread) @ sol[:n] + sol[n]
    model = get_family("rbf")(spread=spread).fit(q, y)
    np.testing.assert_allclose(model.predict(qv), expected, atol=1e-9)


def test_ill_conditioning_is_reported_not_returned(data):
    q, y, _, _ = data
    with pytest.raises(IllConditionedError, match="condition number|singular"):
        get_family("rbf")(spread=3.0).fit(q, y)           # far too wide for 150 samples
    dup = np.vstack([q, q[:1]])
    with pytest.raises(IkpipeError, match="singular"):
        get_family("rbf")(spread=0.3).fit(dup, np.vstack([y, y[:1]]))
    # regularization makes the same data solvable, no longer exactly
    model = get_family("rbf")(spread=3.0, regularization=1e-3).fit(q, y)
    assert np.isfinite(model.predict(q)).all()
    assert model.fit_info_[0]["train_max_abs_error"] > 1e-8


def test_newrb_sse_falls_monotonically_and_matches_least_squares(data):
    q, y, _, _ = data
    spread = 0.5
    reported = []
    picks, weights, bias, history = ols_design(q, y, kernel_b(spread), max_neurons=40,
                                               callback=lambda k, m: reported.append((k, m["sse"])),
                                               report_every=10)
    assert len(picks) == 40 and len(set(picks.tolist())) == 40
    assert np.all(np.diff(history) <= 1e-12 * history[0])
    assert history[-1] < 0.05 * history[0]
    a = direct_kernel(q, q[picks], spread)
    for k in (0, 1, 5, 20, 40):   # independent least squares with bias on the first k picks
        design = np.column_stack([np.ones(len(q)), a[:, :k]])
        coef = np.linalg.lstsq(design, y, rcond=None)[0]
        assert history[k] == pytest.approx(((design @ coef - y) ** 2).sum(), rel=1e-8, abs=1e-12)
    coef = np.linalg.lstsq(np.column_stack([np.ones(len(q)), a]), y, rcond=None)[0]
    np.testing.assert_allclose(bias, coef[0], atol=1e-6)
    np.testing.assert_allclose(a @ weights + bias, a @ coef[1:] + coef[0], atol=1e-8)
    assert [k for k, _ in reported] == [10, 20, 30, 40]
    assert reported[-1][1] == pytest.approx(history[-1])


def test_newrb_stops_at_goal(data):
    q, y, qv, _ = data
    free = ols_design(q, y, kernel_b(0.5), max_neurons=60)[3]
    goal = free[25] * 1.0001   # reached at exactly 25 neurons
    model = get_family("rbf")(design="incremental", spread=0.5, goal=goal, max_neurons=60).fit(q, y)
    info = model.fit_info_[0]
    assert info["neurons"] == 25
    assert info["sse_history"][-1] <= goal < info["sse_history"][-2]
    assert info["train_sse"] == pytest.approx(info["sse_history"][-1], rel=1e-6)


def test_spread_search_picks_the_generating_spread():
    """Targets made by an RBF network of spread 0.25 centred on the training inputs (weights summing to
    zero, as the exact design's side condition, plus a bias): only that spread fits the val split exactly."""
    rng = np.random.default_rng(5)
    q, qv = rng.uniform(-1, 1, (120, 2)), rng.uniform(-1, 1, (60, 2))
    w = rng.normal(size=(120, 2))
    w -= w.mean(axis=0)
    y, yv = direct_kernel(q, q, 0.25) @ w + 0.7, direct_kernel(qv, q, 0.25) @ w + 0.7
    grid = [0.15, 0.2, 0.25, 0.3, 0.35]
    model = get_family("rbf")(spread_search=True, spread_grid=grid).fit(q, y, val=(qv, yv))
    info = model.fit_info_[0]
    assert info["spread"] == 0.25
    table = {row["spread"]: row["val_mse"] for row in info["spread_search"]}
    assert table[0.25] < 1e-20 and min(v for s, v in table.items() if s != 0.25) > 1e-5
    with pytest.raises(IkpipeError, match="validation split"):
        get_family("rbf")(spread_search=True).fit(q, y)


@pytest.mark.parametrize("family", ["rbf", "grnn"])
def test_median_spread_metric_ignores_a_few_huge_validation_labels(family):
    """Near-singular J† labels are a few huge values: with them in the validation split the
    median absolute error still finds the generating spread."""
    rng = np.random.default_rng(6)
    q, qv = rng.uniform(-1, 1, (120, 2)), rng.uniform(-1, 1, (200, 2))
    if family == "rbf":    # as test_spread_search_picks_the_generating_spread
        w = rng.normal(size=(120, 2))
        w -= w.mean(axis=0)
        y, yv = direct_kernel(q, q, 0.25) @ w + 0.7, direct_kernel(qv, q, 0.25) @ w + 0.7
    else:   # a GRNN of spread 0.25 interpolating given targets: only spread 0.25 reproduces it
        t = rng.normal(size=(120, 2))
        y = t
        k = direct_kernel(qv, q, 0.25)
        yv = k @ t / k.sum(axis=1, keepdims=True)
    yv = yv.copy()
    yv[:5] += 1e3                                   # five "near-singular" validation labels
    grid = [0.15, 0.2, 0.25, 0.3, 0.35]
    model = get_family(family)(spread_search=True, spread_grid=grid, spread_metric="median_abs").fit(
        q, y, val=(qv, yv))
    info = model.fit_info_[0]
    table = {row["spread"]: row["val_median_abs"] for row in info["spread_search"]}
    assert info["spread"] == 0.25 and table[0.25] < 1e-9 < min(v for s, v in table.items() if s != 0.25)
    with pytest.raises(IkpipeError, match=r"spread_metric: Input should be 'mse' or 'median_abs', got 'max'"):
        get_family(family)(spread_metric="max").check_hyper()


def test_spread_search_skips_ill_conditioned_spreads(data):
    q, y, qv, yv = data
    model = get_family("rbf")(spread_search=True, spread_grid=[0.2, 5.0]).fit(q, y, val=(qv, yv))
    table = model.fit_info_[0]["spread_search"]
    assert table[1] == {"spread": 5.0, "val_mse": math.inf} and model.fit_info_[0]["spread"] == 0.2


def test_prediction_in_small_blocks_equals_direct_formula(data, monkeypatch):
    q, y, qv, _ = data
    model = get_family("rbf")(spread=0.15).fit(q, y)
    sub = model.submodels_[0]
    expected = direct_kernel(qv, sub["centres"], 0.15) @ sub["weights"] + sub["bias"]
    monkeypatch.setattr(kernels, "CHUNK_ELEMENTS", 7 * len(q))   # 7 rows per block, last one partial
    np.testing.assert_allclose(model.predict(qv), expected, atol=1e-10)


def test_minmax_input_scaling_maps_inputs_to_unit_box(data):
    q, y, qv, _ = data
    lo, hi = q.min(axis=0), q.max(axis=0)
    unit = lambda a: 2.0 * (a - lo) / (hi - lo) - 1.0   # noqa: E731 - mapminmax written out
    scaled = get_family("rbf")(spread=0.15, input_scaling="minmax").fit(2.0 * q + 5.0, y)
    plain = get_family("rbf")(spread=0.15).fit(unit(q), y)
    np.testing.assert_allclose(scaled.submodels_[0]["centres"], unit(q), atol=1e-12)
    np.testing.assert_allclose(scaled.predict(2.0 * qv + 5.0), plain.predict(unit(qv)), atol=1e-9)
    with pytest.raises(IkpipeError, match="input_scaling"):
        get_family("rbf")(input_scaling="zscore").fit(q, y)


@pytest.mark.parametrize("hyper", [{"spread": 0.15}, {"design": "incremental", "spread": 0.4, "max_neurons": 30}])
def test_save_load_predict_identical(data, tmp_path, hyper):
    q, y, qv, _ = data
    model = get_family("rbf")(**hyper).fit(q, y, dataset_hash="abc")
    model.save(tmp_path / "m")
    loaded = load_model(tmp_path / "m")
    assert type(loaded).family == "rbf" and loaded.dataset_hash_ == "abc"
    assert np.array_equal(loaded.predict(qv), model.predict(qv))


def test_bad_hyper_parameters_raise(data):
    q, y, _, _ = data
    for hyper, msg in [({"design": "newrbe"}, "design"), ({"spread": 0}, "spread"), ({"max_neurons": 0}, "max_neurons"),
                       ({"spread_grid": []}, "spread_grid"), ({"regularization": -1.0}, "regularization")]:
        with pytest.raises(IkpipeError, match=msg):
            get_family("rbf")(**hyper).fit(q, y)


def planar_data(n, seed):
    from ikpipe.kinematics import load_robot
    robot = load_robot("planar3r")
    q = np.random.default_rng(seed).uniform(robot.lower, robot.upper, (n, robot.dof))
    return robot, q, robot.dls(q, 0.01).reshape(n, -1)


@pytest.mark.parametrize("hyper", [{"spread": 0.3},
                                   {"design": "incremental", "spread": 0.6, "max_neurons": 40,
                                    "group_columns": [[1], [2]], "features": "sincos", "base_rotation": True}])
def test_c_export_reproduces_predict(hyper):
    """The C kernel sum compiles with the export's strict flags and matches predict."""
    from ikpipe.export import c as c_export
    robot, q, y = planar_data(300, 1)
    model = get_family("rbf")(**hyper).fit(q, y, robot=robot)
    export = c_export.generate(model, "k")
    assert f"[{model.fit_info_[0]['neurons']}][" in export.files["k.c"]
    checks = c_export.verify(export, model, robot, n=200)
    assert all(c.max_error < 1e-12 for c in checks)


@pytest.mark.parametrize("family", ["rbf", "grnn"])
def test_spread_unit_spacing_counts_spreads_in_the_inputs_nearest_neighbour_distance(family):
    """On a lattice of step 0.1 every input's nearest neighbour is 0.1 away: spread 1.5 in spacing
    units is spread 0.15 in input units, for the one spread and for each grid entry."""
    axis = np.arange(12) * 0.1
    q = np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, 2)
    y = np.c_[np.sin(3 * q[:, 0]) * q[:, 1], np.cos(2 * q[:, 1])]
    qv = np.random.default_rng(8).uniform(0.0, 1.1, (50, 2))
    relative = get_family(family)(spread=1.5, spread_unit="spacing").fit(q, y)
    absolute = get_family(family)(spread=0.15).fit(q, y)
    assert relative.fit_info_[0]["input_spacing"] == pytest.approx(0.1, rel=1e-12)
    np.testing.assert_allclose(relative.predict(qv), absolute.predict(qv), rtol=1e-9, atol=1e-12)
    searched = get_family(family)(spread_search=True, spread_grid=[1.0, 1.5], spread_unit="spacing").fit(
        q, y, val=(qv, absolute.predict(qv)))
    assert [row["spread"] for row in searched.fit_info_[0]["spread_search"]] == pytest.approx([0.1, 0.15])
    with pytest.raises(IkpipeError, match="most training inputs repeat"):
        get_family(family)(spread_unit="spacing").fit(np.repeat(q[:3], 4, axis=0), np.repeat(y[:3], 4, axis=0))
    with pytest.raises(IkpipeError, match=r"spread_unit: Input should be 'input' or 'spacing', got 'metres'"):
        get_family(family)(spread_unit="metres").check_hyper()
