"""C export of a learned model: compiles cleanly as C99, reproduces model.predict to
1e-12 on >= 1,000 configurations, integrates θ̇ = J†·ẋ, and a corrupted export fails
with exit 1 and writes nothing."""

from __future__ import annotations

import json
import re
from types import SimpleNamespace

import numpy as np
import pytest
from test_export_text import TITAN_COLUMNS, tiny_mlp
from typer.testing import CliRunner

from ikpipe.cli import app
from ikpipe.errors import IkpipeError
from ikpipe.export import VerificationError, c, export_model
from ikpipe.export.cbuild import run_harness


@pytest.mark.parametrize("robot_name,columns,features,base_rotation", [
    ("titan2", TITAN_COLUMNS, "angles", False),
    ("titan2", TITAN_COLUMNS, "sincos", True),
    ("planar3r", None, "sincos", True),
])
def test_c_reproduces_predict_and_step(tmp_path, robot_name, columns, features, base_rotation):
    robot, model = tiny_mlp(robot_name, group_columns=columns, features=features, base_rotation=base_rotation)
    report = export_model(model, robot, ["c"], tmp_path)["c"]
    assert all(ch["configurations"] >= 1000 and ch["max_relative_error"] <= 1e-12 for ch in report["checks"])
    source = (tmp_path / "c" / "ikpipe.c").read_text()
    assert "malloc" not in source
    # every file-scope object is read-only: no mutable state
    assert all("const" in line or "(" in line for line in source.splitlines() if line.startswith("static "))
    # independent check of the compiled step: q + dt * J†(q) ẋ with J† from Python
    rng = np.random.default_rng(5)
    q = robot.lower + rng.random((20, robot.dof)) * (robot.upper - robot.lower)
    xdot = rng.uniform(-1, 1, (20, robot.task_dim))
    export = c.generate(model)
    pinv_c, q_next, status = run_harness(export, q, xdot, 0.02)
    assert np.array_equal(status, np.zeros(20))         # fitted on the whole joint box: q lies inside
    pinv = model.predict(q).reshape(20, robot.dof, robot.task_dim)
    expected = q + 0.02 * np.array([[sum(pinv[n, r, k] * xdot[n, k] for k in range(robot.task_dim))
                                     for r in range(robot.dof)] for n in range(20)])
    np.testing.assert_allclose(q_next, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pinv_c, pinv.reshape(20, -1), rtol=0, atol=1e-12 * max(1, np.abs(pinv).max()))


def test_unsupported_family_is_a_clear_error():
    fake = SimpleNamespace(family="anfis_test_only", dof_=3, task_dim_=2)
    with pytest.raises(IkpipeError, match="C export not supported for anfis_test_only yet"):
        c.generate(fake)


def test_corrupted_c_fails_verification(tmp_path, monkeypatch):
    robot, model = tiny_mlp("titan2", group_columns=TITAN_COLUMNS)
    model.save(tmp_path / "model")
    original = c.MODEL_SOURCES["mlp"]

    def corrupted(m, name):   # one output scale off by 1e-9 relative
        src = original(m, name)
        first = re.search(r"_y_half\[\d+\] = \{\n    ([-0-9.e]+)", src).group(1)
        return src.replace(first, repr(float(first) * (1 + 1e-9)), 1)

    monkeypatch.setitem(c.MODEL_SOURCES, "mlp", corrupted)
    with pytest.raises(VerificationError, match=r"differs from Python at configuration #\d+"):
        export_model(model, robot, ["c"], tmp_path / "direct")
    result = CliRunner().invoke(app, ["export", "titan2", "mlp", "--model", str(tmp_path / "model"),
                                      "--format", "text,c", "--out", str(tmp_path / "out")])
    assert result.exit_code == 1, result.output
    assert "J†[" in result.output and "configuration #" in result.output
    assert not (tmp_path / "out").exists()           # nothing written, not even the format that passed


def test_cli_exports_several_formats(tmp_path):
    robot, model = tiny_mlp("planar3r")
    model.save(tmp_path / "model")
    result = CliRunner().invoke(app, ["export", "planar3r", "mlp", "--model", str(tmp_path / "model"),
                                      "--format", "text,c,onnx", "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    for fmt, name in (("text", "weights.txt"), ("c", "ikpipe.h"), ("onnx", "pinv.onnx")):
        assert (tmp_path / "out" / fmt / name).is_file()
        checks = json.loads((tmp_path / "out" / fmt / "verification.json").read_text())["checks"]
        assert checks and all(ch["max_error_over_allowed"] <= 1 for ch in checks)
    wrong = CliRunner().invoke(app, ["export", "planar3r", "rbf", "--model", str(tmp_path / "model"),
                                     "--out", str(tmp_path / "o2")])
    assert wrong.exit_code == 2 and "holds a 'mlp' model" in wrong.output

