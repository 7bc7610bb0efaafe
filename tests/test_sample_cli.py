"""`ikpipe sample`: one clear message, exit code 2 and nothing written for every kind of bad input."""

import numpy as np
import pytest
from typer.testing import CliRunner

from ikpipe.cli import app
from ikpipe.dataset import read_attrs, read_split

runner = CliRunner()

GOOD_JOINT = "{type: revolute, a: 1.0, alpha_deg: 0, d: 0, min_deg: -90, max_deg: 90}"


def robot_file(tmp_path, body):
    path = tmp_path / "arm.yaml"
    path.write_text(body)
    return path


def run_sample(*args):
    return runner.invoke(app, ["sample", *map(str, args)])


def test_sample_writes_a_dataset_from_a_user_robot_file(tmp_path):
    arm = robot_file(tmp_path, f"name: arm2\ntask: [x, y]\njoints:\n  - {GOOD_JOINT}\n  - {GOOD_JOINT}\n")
    out = tmp_path / "d.h5"
    result = run_sample(arm, "--n", 100, "--seed", 4, "--out", out)
    assert result.exit_code == 0, result.output
    assert read_attrs(out)["robot"] == "arm2"
    assert read_split(out, "train")["pinv"].shape == (70, 2, 2)


def test_sample_with_a_bundled_robot_and_sobol(tmp_path):
    out = tmp_path / "t.h5"
    result = run_sample("titan2", "--n", 64, "--sampler", "sobol", "--split", "0.5,0.25,0.25", "--out", out)
    assert result.exit_code == 0, result.output
    q = read_split(out, "test", ("q",))["q"]
    assert q.shape == (16, 6) and np.isfinite(q).all()


def test_unknown_robot_lists_the_known_ones(tmp_path):
    result = run_sample("puma560", "--out", tmp_path / "x.h5")
    assert result.exit_code == 2
    assert "unknown robot 'puma560'" in result.output
    assert "planar3r, titan2, wam7" in result.output
    assert list(tmp_path.iterdir()) == []


MALFORMED = {
    "missing field": ("name: a\ntask: [x]\njoints:\n  - {type: revolute, a: 1, alpha_deg: 0, min_deg: -1, max_deg: 1}\n",
                      "missing field 'd'"),
    "min not below max": ("name: a\ntask: [x]\njoints:\n  - {type: revolute, a: 1, alpha_deg: 0, d: 0, min_deg: 5, max_deg: 5}\n",
                          "minimum must be below the maximum"),
    "non-numeric value": ("name: a\ntask: [x]\njoints:\n  - {type: revolute, a: long, alpha_deg: 0, d: 0, min_deg: -1, max_deg: 1}\n",
                          "'a' must be a finite number"),
    "no joints": ("name: a\ntask: [x]\njoints: []\n", "at least one joint"),
    "unknown joint type": ("name: a\ntask: [x]\njoints:\n  - {type: spherical, a: 1, alpha_deg: 0, d: 0, min_deg: -1, max_deg: 1}\n",
                           "unknown joint type 'spherical'"),
    "bad task row": (f"name: a\ntask: [x, q]\njoints:\n  - {GOOD_JOINT}\n", "task row 'q' is not one of"),
    "missing task": (f"name: a\njoints:\n  - {GOOD_JOINT}\n", "missing field 'task'"),
    "not yaml": ("name: [unclosed\n", "not valid YAML"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_robot_files_are_rejected(tmp_path, case):
    body, message = MALFORMED[case]
    arm = robot_file(tmp_path, body)
    out = tmp_path / "x.h5"
    result = run_sample(arm, "--out", out)
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert not out.exists()


@pytest.mark.parametrize("args, message", [
    (["--n", "0"], "n must be a whole number > 0"),
    (["--n", "-3"], "n must be a whole number > 0"),
    (["--damping", "-0.5"], "damping λ must be a number from 0 to 1e+06"),
    (["--split", "0.6,0.3,0.3"], "split fractions must sum to 1"),
    (["--split", "a,b,c"], "comma-separated numbers"),
    (["--sampler", "halton"], "unknown sampler 'halton'"),
])
def test_bad_options_exit_2_and_write_nothing(tmp_path, args, message):
    out = tmp_path / "x.h5"
    result = run_sample("planar3r", *args, "--out", out)
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert list(tmp_path.iterdir()) == []


def test_an_output_path_that_cannot_be_written(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    result = run_sample("planar3r", "--n", 10, "--out", blocker / "x.h5")
    assert result.exit_code == 2
    assert "cannot" in result.output and "writable path" in result.output
    result = run_sample("planar3r", "--n", 10, "--out", tmp_path)
    assert result.exit_code == 2 and "is a folder" in result.output


def test_every_setting_an_option_leaves_out_comes_from_the_robots_params_entry(tmp_path):
    import yaml

    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"sample": {"planar3r": {"n": 50, "seed": 3, "damping": 0.05, "sampler": "sobol",
                                                              "split": "0.6,0.2,0.2"}}}))
    from_params, overridden = tmp_path / "a.h5", tmp_path / "b.h5"
    for out, options in ((from_params, []), (overridden, ["--n", "40", "--damping", "0.02"])):
        result = runner.invoke(app, ["sample", "planar3r", "--params", str(params), "--out", str(out), *options])
        assert result.exit_code == 0, result.output
    attrs, other = read_attrs(from_params), read_attrs(overridden)
    assert (attrs["n"], attrs["seed"], attrs["damping"], attrs["sampler"]) == (50, 3, 0.05, "sobol")
    assert len(read_split(from_params, "train")["q"]) == 30           # 0.6 of 50
    assert (other["n"], other["seed"], other["damping"], other["sampler"]) == (40, 3, 0.02, "sobol")
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"sample": {"planar3r": {"n": "many"}}}))
    result = runner.invoke(app, ["sample", "planar3r", "--params", str(bad), "--out", str(tmp_path / "c.h5")])
    assert result.exit_code == 2 and f"{bad}: sample.planar3r.n: Input should be a valid integer, got 'many'" in \
        " ".join(result.output.split())
