"""Input features "jacobian" (thesis §5.2, Figure 5-4): the regressor sees the elements of
J(q) instead of the joint angles; the model keeps the robot so it predicts, saves, loads
and exports (C computes J from the DH table) on its own."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from ikpipe.cli import app
from ikpipe.errors import IkpipeError
from ikpipe.export import export_model
from ikpipe.export.onnx import build as onnx_build
from ikpipe.kinematics import load_robot
from ikpipe.models import get_family, load_model
from ikpipe.models.preprocessing import mapminmax, minmax_range


def finite_difference_jacobian(robot, q, h=1e-6):
    """Task rows of ∂p/∂q by central differences of the FK position (planar arms: x, y)."""
    rows = [("x", "y", "z").index(t) for t in robot.task]
    out = np.empty((len(q), len(rows), robot.dof))
    for j in range(robot.dof):
        dq = np.zeros(robot.dof)
        dq[j] = h
        diff = (robot.fk(q + dq)[:, :3, 3] - robot.fk(q - dq)[:, :3, 3]) / (2 * h)
        out[:, :, j] = diff[:, rows]
    return out


def planar_data(n=300, seed=4):
    robot = load_robot("planar3r")
    q = robot.lower + np.random.default_rng(seed).random((n, 3)) * (robot.upper - robot.lower)
    return robot, q, robot.dls(q, 0.01).reshape(n, -1)


def test_features_are_the_jacobian_elements_row_major():
    robot, q, y = planar_data(50)
    model = get_family("grnn")(features="jacobian", spread=0.3).fit(q, y, robot=robot)
    x = model.input_features(q)
    assert x.shape == (50, 6)                     # 2 task rows x 3 joints: the thesis' six inputs
    np.testing.assert_allclose(x.reshape(50, 2, 3), finite_difference_jacobian(robot, q), atol=1e-8)


def test_round_off_constant_columns_are_treated_as_constant():
    # Titan's J has analytically constant elements that vary by ~1e-14 of round-off
    x = np.column_stack([np.linspace(0, 1, 5), 1.0 + np.array([0, 1e-14, -1e-14, 0, 5e-15]), np.zeros(5)])
    lo, hi = minmax_range(x)
    np.testing.assert_allclose(hi - lo, [1.0, 2.0, 2.0])
    xn = mapminmax(x, lo, hi)
    assert np.abs(xn[:, 1] + 1.0).max() < 1e-13    # round-off stays round-off, not ±1 noise
    robot = load_robot("titan2")
    qt = robot.lower + np.random.default_rng(0).random((400, 6)) * (robot.upper - robot.lower)
    xt = robot.jacobian(qt).reshape(400, -1)
    assert np.abs(mapminmax(xt, *minmax_range(xt))).max() <= 1.0 + 1e-12


@pytest.mark.parametrize("family,hyper", [
    ("anfis", {"partition": "cluster", "n_rules": 6, "epochs": 3, "workers": 1}),   # thesis §5.2.1 with Fig 5-4
    ("fuzzy_ga", {"generations": 2, "population": 6, "parents": 3}),
    ("mlp", {"hidden": [8], "epochs": 5}),
])
def test_jacobian_feature_model_saves_loads_and_exports_to_c_and_text(tmp_path, family, hyper):
    robot, q, y = planar_data()
    model = get_family(family)(features="jacobian", **hyper).fit(q, y, robot=robot)
    model.save(tmp_path / "model")
    loaded = load_model(tmp_path / "model")
    q_test = q[:40] + 0.01
    assert np.array_equal(loaded.predict(q_test), model.predict(q_test))
    assert json.loads((tmp_path / "model" / "model.json").read_text())["robot_yaml"] == robot.source_text
    reports = export_model(loaded, robot, ["c", "text"], tmp_path / "export")
    for fmt in ("c", "text"):      # compiled C (J from the DH table) and the text files match predict
        assert all(c["max_relative_error"] <= 1e-12 for c in reports[fmt]["checks"])
    assert "double x[6];" in (tmp_path / "export" / "c" / "ikpipe.c").read_text()
    if family == "mlp":        # the one family with an ONNX exporter: refused, with the way out
        with pytest.raises(IkpipeError, match="jacobian is not supported.*export it as c or text"):
            onnx_build(model)


def test_jacobian_features_need_the_robot_and_exclude_base_rotation():
    robot, q, y = planar_data(40)
    with pytest.raises(IkpipeError, match="needs the robot"):
        get_family("grnn")(features="jacobian").fit(q, y)
    with pytest.raises(IkpipeError, match="base_rotation: false"):
        get_family("grnn")(features="jacobian", base_rotation=True).fit(q, y, robot=robot)


def test_cli_trains_with_jacobian_features_and_rejects_bad_combinations(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    runner = CliRunner()
    assert runner.invoke(app, ["sample", "planar3r", "--n", "150", "--out", "d.h5"]).exit_code == 0
    ok = runner.invoke(app, ["train", "planar3r", "grnn", "--data", "d.h5", "--out", "m",
                             "--set", "features=jacobian"])
    assert ok.exit_code == 0, ok.output
    assert load_model(tmp_path / "m" / "model").features_ == "jacobian"
    bad = runner.invoke(app, ["train", "planar3r", "grnn", "--data", "d.h5", "--out", "m2",
                              "--set", "features=jacobian", "--set", "base_rotation=true"])
    assert bad.exit_code == 2 and "base_rotation: false" in bad.output
    assert not (tmp_path / "m2").exists()
