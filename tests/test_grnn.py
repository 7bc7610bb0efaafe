"""GRNN family (thesis §4.2.4, §6.3.2): Nadaraya–Watson estimate, underflow fallback, spread search."""

import math

import numpy as np
import pytest

from ikpipe.errors import IkpipeError
from ikpipe.models import get_family, load_model
from ikpipe.models import kernels
from ikpipe.models.grnn import grnn_predict


def nadaraya_watson(x, centres, targets, spread):
    """newgrnn written out one query at a time: Σ a_j t_j / Σ a_j, a_j = exp(-(b‖x − c_j‖)²)."""
    b = math.sqrt(math.log(2.0)) / spread
    out = []
    for xi in x:
        a = np.exp(-(b * np.linalg.norm(centres - xi, axis=1)) ** 2)
        out.append((a[:, None] * targets).sum(axis=0) / a.sum())
    return np.array(out)


@pytest.fixture
def data():
    rng = np.random.default_rng(11)
    q = rng.uniform(-1, 1, (300, 2))
    qv = rng.uniform(-1, 1, (90, 2))
    f = lambda a: np.column_stack([np.sin(3 * a[:, 0]), a[:, 0] * a[:, 1], np.cos(a[:, 1]), a[:, 1] ** 3])  # noqa: E731
    return q, f(q), qv, f(qv)


def test_grnn_equals_nadaraya_watson(data):
    q, y, qv, _ = data
    model = get_family("grnn")().fit(q, y)    # thesis spread 0.2, raw inputs
    assert model.submodels_[0]["spread"] == 0.2
    np.testing.assert_allclose(model.predict(qv), nadaraya_watson(qv, q, y, 0.2), rtol=1e-12, atol=1e-13)
    assert model.count_fallbacks(qv) == 0


def test_blocks_do_not_change_the_estimate(data, monkeypatch):
    q, y, qv, _ = data
    monkeypatch.setattr(kernels, "CHUNK_ELEMENTS", 4 * len(q))    # 4 query rows per block
    out, fallbacks = grnn_predict(qv, q, y, kernels.kernel_b(0.15))
    np.testing.assert_allclose(out, nadaraya_watson(qv, q, y, 0.15), rtol=1e-12, atol=1e-13)
    assert fallbacks == 0


def test_underflow_falls_back_to_nearest_sample_and_is_counted(data):
    q, y, _, _ = data
    model = get_family("grnn")(spread=0.01).fit(q, y)
    far = np.array([[40.0, -3.0], [-25.0, 30.0]])          # every weight is exp(-(83·d)²) = 0
    near = q[:3] + 1e-4
    out = model.predict(np.vstack([near, far]))
    assert model.count_fallbacks(np.vstack([near, far])) == 2 and model.count_fallbacks(far[:1]) == 1
    assert np.isfinite(out).all()
    nearest = np.argmin(((q[None, :, :] - far[:, None, :]) ** 2).sum(axis=2), axis=1)
    # up to the rounding of the identity mapminmax ((y + 1)·2/2 − 1)
    np.testing.assert_allclose(out[3:], y[nearest], rtol=0, atol=4e-16)
    np.testing.assert_allclose(out[:3], nadaraya_watson(near, q, y, 0.01), rtol=1e-10, atol=1e-15)
    np.testing.assert_array_equal(model.predict(np.vstack([near, far])), out)   # predict changes nothing
    # the formula itself would give 0/0 there
    with np.errstate(invalid="ignore"):
        assert np.isnan(nadaraya_watson(far, q, y, 0.01)).all()


def test_spread_search_picks_the_generating_spread(data):
    """Val targets that are the GRNN estimate of spread 0.12 from the training set: that spread fits exactly."""
    q, y, qv, _ = data
    yv = nadaraya_watson(qv, q, y, 0.12)
    grid = [0.05, 0.08, 0.12, 0.2, 0.3]
    model = get_family("grnn")(spread_search=True, spread_grid=grid).fit(q, y, val=(qv, yv))
    info = model.fit_info_[0]
    assert info["spread"] == 0.12 and info["val_mse"] < 1e-25
    assert [row["spread"] for row in info["spread_search"]] == grid
    assert min(row["val_mse"] for row in info["spread_search"] if row["spread"] != 0.12) > 1e-6
    with pytest.raises(IkpipeError, match="validation split"):
        get_family("grnn")(spread_search=True).fit(q, y)


def test_save_load_predict_identical(data, tmp_path):
    q, y, qv, _ = data
    model = get_family("grnn")(spread=0.1, input_scaling="minmax").fit(q, y, dataset_hash="h")
    model.save(tmp_path / "m")
    loaded = load_model(tmp_path / "m")
    assert type(loaded).family == "grnn" and loaded.count_fallbacks(qv) == 0 and loaded.dataset_hash_ == "h"
    assert np.array_equal(loaded.predict(qv), model.predict(qv))


def test_bad_spread_raises(data):
    q, y, _, _ = data
    for spread in (0.0, -1.0, float("nan"), "wide"):
        with pytest.raises(IkpipeError, match="spread"):
            get_family("grnn")(spread=spread).fit(q, y)


def test_c_export_reproduces_predict_including_fallbacks():
    """The C kernel sum matches predict on both paths: with spread 0.005 most verification
    configurations are farther than 0.16 rad from all 60 samples, so every weight underflows."""
    from ikpipe.export import c as c_export
    from ikpipe.export.verify import model_configurations
    from ikpipe.kinematics import load_robot
    robot = load_robot("planar3r")
    rng = np.random.default_rng(2)
    q = rng.uniform(robot.lower, robot.upper, (60, 3))
    model = get_family("grnn")(spread=0.005).fit(q, robot.dls(q, 0.01).reshape(60, -1), robot=robot)
    export = c_export.generate(model, "g")
    checks = c_export.verify(export, model, robot, n=200)
    assert all(c.max_error < 1e-12 for c in checks)
    assert 100 < model.count_fallbacks(model_configurations(model, robot, 200)) < 200   # both paths exercised
    wide = get_family("grnn")(spread=0.5).fit(q, robot.dls(q, 0.01).reshape(60, -1), robot=robot)
    assert all(c.max_error < 1e-12 for c in c_export.verify(c_export.generate(wide, "g"), wide, robot, n=200))
    assert wide.count_fallbacks(model_configurations(wide, robot, 200)) == 0
