"""Working regions: sampling inside them, the conditioning rule, invariant inputs, the model's guard.

The oracles are direct formulas on the stored poses and Jacobians (distances, dot products of tool
axes, numpy's SVD), written here rather than taken from ikpipe.region.
"""

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from ikpipe import dataset as ds
from ikpipe.cli import app
from ikpipe.errors import IkpipeError
from ikpipe.kinematics import invariant_joints, load_robot
from ikpipe.models import get_family
from ikpipe.region import OUTSIDE_JOINT_BOX, OUTSIDE_TASK_REGION, region_from_spec

TITAN_SPEC = {"method": "rejection", "joints_deg": [None, None, [-180, 0], None, None, None], "reference_deg": [0, 60, -110, 30, 0, 0],
              "radius": 12.0, "cone_deg": 25.0}
PLANAR_SPEC = {"method": "rejection", "joints_deg": [None, [0, 130], [0, 130]], "radius": 0.8}


def reference_tcp_and_axis(robot, reference_deg):
    pose = robot.fk(np.radians(reference_deg))[0]
    return pose[:3, 3], pose[:3, 2]


def test_every_titan_sample_lies_in_the_workspace_and_the_acceptance_is_reported(tmp_path):
    robot = load_robot("titan2")
    path = ds.sample(robot, tmp_path / "t.h5", n=400, seed=2, region=region_from_spec(robot, TITAN_SPEC))
    tcp0, axis0 = reference_tcp_and_axis(robot, TITAN_SPEC["reference_deg"])
    for split in ds.SPLITS:
        data = ds.read_split(path, split, fields=("q", "pose"))
        assert np.all(np.linalg.norm(data["pose"][:, :3, 3] - tcp0, axis=1) <= 12.0)
        angle = np.degrees(np.arccos(np.clip(data["pose"][:, :3, 2] @ axis0, -1, 1)))
        assert np.all(angle <= 25.0)
        assert np.all(data["q"][:, 2] <= 0.0)       # the start pose's elbow branch
    attrs = ds.read_attrs(path)
    assert attrs["corners"] is False                # the corners lie outside any task region
    assert attrs["region_kept"] >= 400 and attrs["region_draws"] > attrs["region_kept"]
    assert attrs["region_acceptance"] == pytest.approx(attrs["region_kept"] / attrs["region_draws"])
    # an independent Monte Carlo estimate of the same acceptance (branch box, uniform draws)
    q = np.random.default_rng(7).uniform(robot.lower, robot.upper, (400_000, 6))
    q[:, 2] = np.random.default_rng(8).uniform(-math.pi, 0.0, len(q))
    pose = robot.fk(q)
    inside = (np.linalg.norm(pose[:, :3, 3] - tcp0, axis=1) <= 12.0) & \
             (pose[:, :3, 2] @ axis0 >= math.cos(math.radians(25.0)))
    assert attrs["region_acceptance"] == pytest.approx(inside.mean(), rel=0.3)
    stored = json.loads(attrs["region"])
    assert stored["radius"] == 12.0 and stored["cone"] == pytest.approx(math.radians(25.0))


def test_the_conditioning_rule_drops_ill_conditioned_samples_and_counts_them(tmp_path):
    robot = load_robot("planar3r")
    region = region_from_spec(robot, {"method": "rejection", "min_sigma": 0.5})
    path = ds.sample(robot, tmp_path / "c.h5", n=3000, region=region)
    sigma = np.linalg.svd(ds.read_split(path, "train", fields=("jacobian",))["jacobian"], compute_uv=False)
    assert sigma[:, -1].min() >= 0.5
    attrs = ds.read_attrs(path)
    assert attrs["region_dropped_conditioning"] > 0
    assert attrs["region_kept"] + attrs["region_dropped_conditioning"] == attrs["region_draws"]


def test_a_region_dataset_is_byte_identical_for_the_same_arguments(tmp_path):
    robot = load_robot("planar3r")
    region = region_from_spec(robot, PLANAR_SPEC)
    a = ds.sample(robot, tmp_path / "a.h5", n=800, seed=4, region=region).read_bytes()
    b = ds.sample(robot, tmp_path / "b.h5", n=800, seed=4, region=region).read_bytes()
    c = ds.sample(robot, tmp_path / "c.h5", n=800, seed=5, region=region).read_bytes()
    assert a == b and a != c


def test_an_empty_region_is_refused_with_advice_and_writes_nothing(tmp_path):
    robot = load_robot("titan2")
    region = region_from_spec(robot, {**TITAN_SPEC, "radius": 1e-3})
    with pytest.raises(IkpipeError, match=r"keeps 0 of [\d,]+ draws \(acceptance 0\.00%\); 100 samples need an "
                                          r"acceptance of at least 0\.0001 .* widen radius/box or cone_deg"):
        ds.sample(robot, tmp_path / "e.h5", n=100, region=region)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("spec, message", [
    ({"joints_deg": [None, [0, 200], None]}, "leaves joint 2's limits"),
    ({"joints_deg": [None, None]}, "must list 3 entries"),
    ({"joints_deg": [None, [10, 5], None]}, "minimum must be below the maximum"),
    ({"radius": -1}, "radius must be > 0"),
    ({"radius": "big"}, "radius must be a finite number"),
    ({"box": [[0, 1], [0, 1]]}, r"box must be \[\[x_lo"),
    ({"cone_deg": 0}, r"cone_deg must be in \(0, 180\]"),
    ({"min_sigma": -0.1}, "min_sigma must be >= 0"),
    ({"sphere": 1}, "unknown key"),
    ({"method": "rejection", "joints_deg": [None, [0, 130], [0, 130]], "reference_deg": [0, -10, 20]},
     "reference configuration"),
    ({"joints_deg": [None, [0, 130], [0, 130]]}, "needs radius, box or cone_deg"),
    ({"method": "grid", "radius": 1}, "method must be one of task, rejection"),
    ({"method": "rejection", "radius": 1, "self_motion_deg": 5}, "applies to method: task only"),
    ({"radius": 1, "jitter_deg": -1}, "jitter_deg must be from 0 to 180"),
    ([1, 2], "must be a mapping"),
])
def test_bad_region_specs_are_refused(spec, message):
    with pytest.raises(IkpipeError, match=message):
        region_from_spec(load_robot("planar3r"), spec)


def test_sample_cli_reads_the_region_from_params_and_refuses_an_empty_one(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("sample:\n  planar3r: {region: {method: rejection, joints_deg: [null, [0, 130], [0, 130]], "
                      "radius: 0.8}}\n")
    runner = CliRunner()
    out = tmp_path / "p.h5"
    result = runner.invoke(app, ["sample", "planar3r", "--n", "500", "--params", str(params), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "kept" in result.output and "draws" in result.output
    assert json.loads(ds.read_attrs(out)["region"])["radius"] == 0.8
    bad = tmp_path / "bad.h5"
    result = runner.invoke(app, ["sample", "planar3r", "--n", "500", "--region", "{method: rejection, radius: 1.0e-6}",
                                 "--out", str(bad)])
    assert result.exit_code == 2
    assert "samples need an acceptance of at least" in result.output and "Traceback" not in result.output
    assert not bad.exists()
    result = runner.invoke(app, ["sample", "planar3r", "--region", "{radius: [", "--out", str(bad)])
    assert result.exit_code == 2 and "not valid YAML" in result.output


@pytest.mark.parametrize("name, expected", [("planar3r", []), ("titan2", [5]), ("wam7", [6])])
def test_invariant_joints_are_the_ones_the_jacobian_ignores(name, expected):
    robot = load_robot(name)
    q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (300, robot.dof))
    assert invariant_joints(robot, q) == expected
    # the oracle: a finite difference of J along each joint, zero exactly for the invariant ones
    h = 1e-6
    for j in range(robot.dof):
        dq = np.zeros(robot.dof)
        dq[j] = h
        slope = np.max(np.abs(robot.jacobian(q + dq) - robot.jacobian(q - dq))) / (2 * h)
        assert (slope < 1e-6) == (j in expected)


def test_a_model_records_its_region_and_inputs_and_reports_configurations_outside(tmp_path):
    robot = load_robot("titan2")
    region = region_from_spec(robot, TITAN_SPEC)
    path = ds.sample(robot, tmp_path / "t.h5", n=300, region=region)
    train = ds.read_split(path, "train")
    model = get_family("grnn")(spread=0.3, base_rotation=True).fit(
        train["q"], train["pinv"].reshape(len(train["q"]), -1), robot=robot, region=ds.dataset_region(path, robot.dof))
    assert model.input_joints_ == [1, 2, 3, 4] and model.invariant_joints_ == [5]
    model.save(tmp_path / "m")
    doc = json.loads((tmp_path / "m" / "model.json").read_text())
    assert doc["invariant_joints"] == [5] and doc["region"]["radius"] == 12.0
    loaded = type(model).load(tmp_path / "m")
    tcp0, axis0 = reference_tcp_and_axis(robot, TITAN_SPEC["reference_deg"])
    q = np.random.default_rng(3).uniform(robot.lower, robot.upper, (2000, 6))
    q[:1000] = train["q"][np.arange(1000) % len(train["q"])] + 0.05 * np.random.default_rng(4).standard_normal(
        (1000, 6))
    pose = robot.fk(q)
    task_out = (np.linalg.norm(pose[:, :3, 3] - tcp0, axis=1) > 12.0) | \
               (pose[:, :3, 2] @ axis0 < math.cos(math.radians(25.0)))
    joint_out = (q[:, 2] > 0.0) | np.any((q[:, :5] < robot.lower[:5]) | (q[:, :5] > robot.upper[:5]), axis=1)
    expected = np.where(joint_out, OUTSIDE_JOINT_BOX, 0) | np.where(task_out, OUTSIDE_TASK_REGION, 0)
    status = loaded.region_status(q)
    np.testing.assert_array_equal(status, expected)
    assert 0 < np.count_nonzero(status == 0) < len(q)
    # q6 changes neither the prediction nor (a continuous joint) the status
    moved = q.copy()
    moved[:, 5] += 4.0
    np.testing.assert_array_equal(loaded.predict(moved), loaded.predict(q))
    np.testing.assert_array_equal(loaded.region_status(moved), status)
