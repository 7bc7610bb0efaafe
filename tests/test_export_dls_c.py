"""Exported conventional DLS in C: specialised straight-line code that agrees with
Robot.dls, satisfies the DLS normal equations, and fails loudly when wrong."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from ikpipe.cli import app
from ikpipe.export import VerificationError, dls_c
from ikpipe.export.cbuild import run_harness
from ikpipe.export.verify import configurations, relative_error
from ikpipe.kinematics import load_robot

LAMBDA = 0.01


@pytest.mark.parametrize("name", ["planar3r", "titan2", "wam7"])
def test_dls_c_matches_robot_dls(name):
    robot = load_robot(name)
    export = dls_c.generate(robot, LAMBDA)
    q = configurations(robot, 1000, 0)
    pinv_c, _, status = run_harness(export, q, np.zeros((len(q), robot.task_dim)), 0.0)
    assert not status.any()
    pinv_py = robot.dls(q, LAMBDA).reshape(len(q), -1)
    err = relative_error(pinv_c, pinv_py).max(axis=1)
    # within rounding everywhere; within 1e-12 except at badly conditioned configurations
    assert np.all(err <= dls_c.allowed_error(robot, q, LAMBDA))
    assert np.mean(err <= 1e-12) >= 0.98
    # independent of either solver: (JᵀJ + λ²I) J† = Jᵀ
    jac = robot.jacobian(q)
    jp = pinv_c.reshape(len(q), robot.dof, robot.task_dim)
    lhs = (np.swapaxes(jac, 1, 2) @ jac + LAMBDA**2 * np.eye(robot.dof)) @ jp
    rhs = np.swapaxes(jac, 1, 2)
    assert np.max(np.abs(lhs - rhs)) <= 1e-8 * np.abs(rhs).max()


def test_titan_source_is_specialised():
    source = dls_c.generate(load_robot("titan2"), LAMBDA).files["ikpipe.c"]
    body = source.split("int ikpipe_pinv", 1)[1].split("int ikpipe_step", 1)[0]
    assert "for (" not in body                              # unrolled
    assert "cos(q[4] + 1.5707963267948966)" in body         # yaw offset folded into the argument
    assert "cos(q[5])" not in body                          # roll does not move the Jacobian's point
    assert not re.search(r"\* (0\.0|1\.0)\b|\b(0\.0|1\.0) \*|\+ 0\.0\b|\b0\.0 \+", body)   # no 0, 1 terms
    assert "e-17" not in body                               # cos 90° is 0, not 6.1e-17


def test_cli_dls_export_and_corruption(tmp_path, monkeypatch):
    ok = CliRunner().invoke(app, ["export-dls", "wam7", "--out", str(tmp_path / "ok"),
                                  "--damping", "0.02"])
    assert ok.exit_code == 0, ok.output
    report = json.loads((tmp_path / "ok" / "c" / "verification.json").read_text())
    assert report["damping"] == 0.02 and report["checks"][0]["configurations"] >= 1000
    assert "lambda = 0.02" in (tmp_path / "ok" / "c" / "ikpipe.h").read_text()
    not_a_family = CliRunner().invoke(app, ["export", "wam7", "dls", "--out", str(tmp_path / "x")])
    assert not_a_family.exit_code == 2 and "unknown model family 'dls'" in not_a_family.output
    assert "export-dls" in " ".join(not_a_family.output.split())

    original = dls_c.generate
    monkeypatch.setattr(dls_c, "generate", lambda robot, damping, prefix="ikpipe": original(robot, damping * 1.5,
                                                                                            prefix))
    with pytest.raises(VerificationError, match=r"differs from Python at configuration #\d+ q = .*relative error .* > "
                                                r"allowed"):
        dls_c.verify(dls_c.generate(load_robot("planar3r"), LAMBDA), load_robot("planar3r"), LAMBDA)
    bad = CliRunner().invoke(app, ["export-dls", "planar3r", "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 1
    assert "differs from Python at configuration #" in bad.output
    assert not (tmp_path / "bad" / "c").exists()


def test_without_damping_the_dls_export_takes_the_robots_sample_damping_from_the_params(tmp_path):
    import yaml

    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"sample": {"planar3r": {"damping": 0.05}}}))
    for args, expected in ((["--params", str(params)], 0.05), ([], 0.01), (["--params", str(params), "--damping", "0.02"], 0.02)):
        out = tmp_path / f"dls_{expected}"
        result = CliRunner().invoke(app, ["export-dls", "planar3r", "--out", str(out), *args])
        assert result.exit_code == 0, result.output
        assert json.loads((out / "c" / "verification.json").read_text())["damping"] == expected
        assert f"lambda = {expected}" in (out / "c" / "ikpipe.h").read_text()
