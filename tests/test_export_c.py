"""C export of a learned model: compiles cleanly as C99, reproduces model.predict to
1e-12 on >= 1,000 configurations, integrates θ̇ = J†·ẋ, its batch entry writes what single
calls write, its tansig is tanh to a few ulp, and a corrupted export fails with exit 1 and
writes nothing."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import subprocess
import tempfile
from pathlib import Path
from types import SimpleNamespace

import mpmath
import numpy as np
import pytest
from test_export_region import SPECS, oracle_status, probe_configurations, region_mlp
from test_export_text import TITAN_COLUMNS, flipped_titan_mlp, tiny_mlp
from typer.testing import CliRunner

from ikpipe.cli import app
from ikpipe.errors import IkpipeError
from ikpipe.export import VerificationError, c, export_model
from ikpipe.export.cbuild import build, run_harness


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


def test_c_of_a_robot_turning_about_minus_z_matches_predict(tmp_path):
    """The flipped Titan (joint 1 about -z of the base frame): the compiled J† rotates by -q₁ as
    model.predict does."""
    robot, model = flipped_titan_mlp(tmp_path)
    assert model.base_rotation_sign_ == -1
    report = export_model(model, robot, ["c"], tmp_path / "out")["c"]
    assert all(ch["configurations"] >= 1000 and ch["max_relative_error"] <= 1e-12 for ch in report["checks"])
    q = robot.lower + np.random.default_rng(6).random((50, robot.dof)) * (robot.upper - robot.lower)
    pinv_c, _, status = run_harness(c.generate(model), q, np.zeros((50, robot.task_dim)), 0.01)
    assert np.array_equal(status, np.zeros(50))
    expected = model.predict(q)
    np.testing.assert_allclose(pinv_c, expected, rtol=0, atol=1e-12 * max(1, np.abs(expected).max()))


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


TANSIG_MAIN = """#include <stdio.h>
#include <math.h>
%s
int main(int argc, char **argv)
{
    FILE *in = fopen(argv[1], "rb"), *out = fopen(argv[2], "wb");
    double x, y;
    (void)ikpipe_tansig_layer;
    if (argc != 3 || in == NULL || out == NULL) return 2;
    while (fread(&x, sizeof x, 1, in) == 1) {
        y = ikpipe_tansig(x);
        if (fwrite(&y, sizeof y, 1, out) != 1) return 4;
    }
    return fclose(out) == 0 ? 0 : 4;
}
"""


TANSIG_LAYER_MAIN = """#include <stdio.h>
#include <stdlib.h>
#include <math.h>
%s
int main(int argc, char **argv)
{
    FILE *in = fopen(argv[1], "rb"), *out = fopen(argv[2], "wb");
    double *v = malloc(sizeof *v * 100000);
    int n;
    if (argc != 3 || in == NULL || out == NULL || v == NULL) return 2;
    n = (int)fread(v, sizeof *v, 100000, in);
    ikpipe_tansig_layer(v, n);
    if (fwrite(v, sizeof *v, n, out) != (size_t)n) return 4;
    return fclose(out) == 0 ? 0 : 4;
}
"""


def run_c_tansig(x: np.ndarray, harness: str = TANSIG_MAIN) -> np.ndarray:
    """The exported ikpipe_tansig (built with the export's flags) at every x; with
    TANSIG_LAYER_MAIN, its whole-layer form on x as one array."""
    with tempfile.TemporaryDirectory() as tmp:
        exe = build({"t.c": harness % c.tansig_c()}, Path(tmp), "t")
        np.asarray(x, np.float64).tofile(Path(tmp) / "x.bin")
        subprocess.run([str(exe), str(Path(tmp) / "x.bin"), str(Path(tmp) / "y.bin")], check=True)
        return np.fromfile(Path(tmp) / "y.bin")


def test_tansig_is_tanh_to_3_ulp():
    mpmath.mp.prec = 160
    rng = np.random.default_rng(0)
    half_nodes = (np.arange(0, 310) + 0.5) / 16     # where the nearest table node changes
    x = np.concatenate([
        np.geomspace(5e-324, 1e-300, 300), np.geomspace(1e-300, 1e-3, 2000),   # subnormal and tiny
        np.geomspace(1e-3, 25.0, 6000), rng.uniform(-3.0, 3.0, 6000), rng.uniform(-20.0, 20.0, 4000),
        (half_nodes[:, None] + np.array([-1e-12, -4e-16, 0.0, 4e-16, 1e-12])).ravel(),
        np.nextafter(19.1, 0.0) - np.arange(200) * 1e-4,            # just below saturation
        [19.06, 19.07, 19.1, 20.0, 22.0, 1e3, 1e300, 1.7976931348623157e308]])
    x = np.concatenate([x, -x])
    got = run_c_tansig(x)
    ref = np.array([float(mpmath.tanh(mpmath.mpf(float(v)))) for v in x])    # correctly rounded
    ulp = np.array([math.ulp(r) if r else 5e-324 for r in ref])
    assert np.max(np.abs(got - ref) / ulp) <= 3.0
    assert np.all(np.signbit(got) == np.signbit(x))
    special = run_c_tansig(np.array([0.0, -0.0, np.inf, -np.inf, np.nan]))
    assert special[0] == 0.0 and not np.signbit(special[0]) and special[1] == 0.0 and np.signbit(special[1])
    assert special[2] == 1.0 and special[3] == -1.0 and np.isnan(special[4])
    # the layer form (two lanes at a time) is the scalar one bit for bit, specials in any lane, odd n
    mixed = np.concatenate([x, [0.0, -0.0, np.inf, 0.3, -np.inf, np.nan, 19.1, -1e-310, 0.5]])
    layer = run_c_tansig(mixed, TANSIG_LAYER_MAIN)
    np.testing.assert_array_equal(layer.view(np.uint64)[:len(x)], got.view(np.uint64))
    np.testing.assert_array_equal(layer[len(x):], run_c_tansig(mixed[len(x):]))
    assert len(mixed) % 2 == 1 and np.signbit(layer[len(x) + 1]) and np.isnan(layer[len(x) + 5])


BATCH_MAIN = """#include <stdio.h>
#include <stdlib.h>
#include "ikpipe.h"
int main(int argc, char **argv)
{
    FILE *in = fopen(argv[1], "rb"), *out = fopen(argv[2], "wb");
    const int n = atoi(argv[3]);
    double *q = malloc(sizeof(double) * IKPIPE_DOF * n);
    double *pinv = malloc(sizeof(double) * IKPIPE_DOF * IKPIPE_TASK * n);
    double status;
    if (argc != 4 || in == NULL || out == NULL || q == NULL || pinv == NULL) return 2;
    if (fread(q, sizeof(double) * IKPIPE_DOF, n, in) != (size_t)n) return 3;
    status = (double)ikpipe_pinv_batch(n, q, pinv);
    if (fwrite(pinv, sizeof(double) * IKPIPE_DOF * IKPIPE_TASK, n, out) != (size_t)n
        || fwrite(&status, sizeof status, 1, out) != 1) return 4;
    return fclose(out) == 0 ? 0 : 4;
}
"""


def run_batch(export, q: np.ndarray) -> tuple[np.ndarray, int]:
    """One ikpipe_pinv_batch call on all of q: (J† (N, dof*task), the status it returned)."""
    with tempfile.TemporaryDirectory() as tmp:
        exe = build({**export.files, "batch.c": BATCH_MAIN}, Path(tmp), "batch")
        np.ascontiguousarray(q, np.float64).tofile(Path(tmp) / "q.bin")
        subprocess.run([str(exe), str(Path(tmp) / "q.bin"), str(Path(tmp) / "out.bin"), str(len(q))], check=True)
        out = np.fromfile(Path(tmp) / "out.bin")
    return out[:-1].reshape(len(q), -1), int(out[-1])


def test_batch_writes_what_single_calls_write():
    spec = SPECS["titan2"]
    robot, model = region_mlp("titan2", spec)
    q = probe_configurations(robot, spec)
    expected = oracle_status(robot, spec, q)
    export = c.generate(model)
    single, _, status = run_harness(export, q, np.zeros((len(q), robot.task_dim)), 0.0)
    batch, batch_status = run_batch(export, q)
    assert np.array_equal(batch.view(np.uint64), single.view(np.uint64))    # bit for bit
    assert batch_status == np.bitwise_or.reduce(expected) == 3
    inside = q[expected == 0][:7]
    assert run_batch(export, inside)[1] == 0
    assert "int ikpipe_pinv_batch(int n, const double *q, double *pinv);" in export.files["ikpipe.h"]


@pytest.mark.parametrize("wrong,message", [
    ("status |= ikpipe_pinv(q, pinv);", r"ikpipe_pinv_batch returned status \d+ for the 64 configurations from #"),
    ("pinv += IKPIPE_DOF * IKPIPE_TASK)", r"ikpipe_pinv_batch wrote another J† than ikpipe_pinv at configuration #"),
])
def test_a_wrong_batch_fails_verification(wrong, message):
    spec = SPECS["planar3r"]
    robot, model = region_mlp("planar3r", spec)
    export = c.generate(model)
    right = {"status |= ikpipe_pinv(q, pinv);": "status = ikpipe_pinv(q, pinv);",        # the last status only
             "pinv += IKPIPE_DOF * IKPIPE_TASK)": "pinv += IKPIPE_DOF * IKPIPE_TASK - 1)"}[wrong]   # overlapping
    source = export.files["ikpipe.c"]
    assert source.count(wrong) == 1
    export = dataclasses.replace(export, files={**export.files, "ikpipe.c": source.replace(wrong, right)})
    with pytest.raises(VerificationError, match=message):
        c.verify(export, model, robot)
