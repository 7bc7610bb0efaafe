"""`ikpipe region` and ikpipe.region_report: what a working region holds, each figure recomputed
independently here (the draws from the seed, numpy SVDs, a hand-written planar Jacobian)."""

import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from ikpipe import taskspace
from ikpipe.cli import app
from ikpipe.kinematics import load_robot
from ikpipe.region import region_from_spec
from ikpipe.region_report import CHUNK, SINGULAR_SIGMA, descend, region_report

runner = CliRunner()

PLANAR_REGION = {"method": "rejection", "joints_deg": [None, [0, 130], [0, 130]], "radius": 2.9}
PLANAR_REGION_TEXT = "{method: rejection, joints_deg: [null, [0, 130], [0, 130]], radius: 2.9}"
TITAN_REGION = {"reference_deg": [0, 60, -110, 30, 0, 0], "radius": 12.0, "cone_deg": 25.0}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def planar_jacobian(q):
    """The x, y Jacobian of a planar 3R arm with 1 m links, written out by hand: column i is the sum over
    the links k >= i of (-sin φ_k, cos φ_k), φ_k = q_1 + ... + q_k. q (dof,) → (2, 3)."""
    phi = np.cumsum(q)
    return np.array([[-np.sin(phi[i:]).sum() for i in range(3)], [np.cos(phi[i:]).sum() for i in range(3)]])


def numpy_sigma_min(jacobian):
    return np.linalg.svd(jacobian, compute_uv=False)[..., -1]


@pytest.fixture(scope="module")
def planar():
    robot = load_robot("planar3r")
    region = region_from_spec(robot, PLANAR_REGION)
    return robot, region, region_report(robot, region, n=5000, seed=3, damping=0.01)


@pytest.fixture(scope="module")
def titan():
    robot = load_robot("titan2")
    region = region_from_spec(robot, TITAN_REGION)
    n = CHUNK + 400   # two chunks: the stream must not depend on them
    return robot, region, n, region_report(robot, region, n=n, seed=5, damping=0.01)


# -- 1. the stretched planar arm --------------------------------------------------------------

def test_planar_rejection_draws_are_the_seeded_uniform_box_kept_inside(planar):
    robot, region, report = planar
    u = np.random.default_rng(3).random((5000, 3))
    q = region.joint_lower + u * (region.joint_upper - region.joint_lower)
    tcp = np.stack([np.cos(np.cumsum(q, axis=1)).sum(axis=1), np.sin(np.cumsum(q, axis=1)).sum(axis=1)], axis=1)
    reference_tcp = np.array([np.cos(np.cumsum(region.reference_q)).sum(), np.sin(np.cumsum(region.reference_q)).sum()])
    inside = np.linalg.norm(tcp - reference_tcp, axis=1) <= 2.9
    assert 0 < inside.sum() < 5000
    np.testing.assert_allclose(report.draws.q, q[inside], rtol=0, atol=0)
    assert (report.draws.drawn, report.draws.outside) == (5000, int((~inside).sum()))
    assert report.method == "rejection" and report.branch.redundancy == 1


def test_planar_descent_finds_the_stretched_arm(planar):
    robot, region, report = planar
    descent = report.singular.descent
    assert descent.found and descent.steps <= descent.budget
    q_deg = np.degrees(descent.q)
    assert abs(q_deg[1]) < 1.0 and abs(q_deg[2]) < 1.0
    sigma = numpy_sigma_min(planar_jacobian(descent.q))
    assert sigma < SINGULAR_SIGMA
    assert descent.sigma == pytest.approx(sigma, abs=1e-9)
    # it started at the region's worst-conditioned configuration (hand-written Jacobian)
    own = np.array([numpy_sigma_min(planar_jacobian(q)) for q in report.draws.q])
    assert report.singular.start == int(np.argmin(own))
    assert own.min() > 1e-3   # the region itself is not singular: the descent did the work


def test_planar_distances_to_the_region_and_the_reference(planar):
    robot, region, report = planar
    q_sing = report.singular.descent.q
    distances = np.linalg.norm(np.degrees(report.draws.q - q_sing), axis=1)
    assert report.singular.distance_nearest == pytest.approx(distances.min(), rel=1e-12)
    assert report.singular.nearest == int(np.argmin(distances))
    assert report.singular.distance_reference == pytest.approx(np.linalg.norm(np.degrees(region.reference_q - q_sing)),
                                                               rel=1e-12)
    # the region reaches toward the stretched arm (q2, q3 >= 0): its nearest configuration is close
    assert 0 < report.singular.distance_nearest < 10.0
    assert region.status(robot, report.draws.q[report.singular.nearest])[0] == 0


def test_a_descent_blocked_by_the_limits_says_none_found(tmp_path):
    joint = "{{type: revolute, a: 1.0, alpha_deg: 0, d: 0, min_deg: {lo}, max_deg: 130}}"
    arm = tmp_path / "bent.yaml"   # q2, q3 >= 20 deg: the stretched arm q2 = q3 = 0 is outside the limits
    arm.write_text("name: bent\ntask: [x, y]\njoints:\n" + "".join(
        f"  - {joint.format(lo=lo)}\n" for lo in (-130, 20, 20)))
    robot = load_robot(arm)
    descent = descend(robot, np.radians([10.0, 25.0, 25.0]))
    assert not descent.found and descent.steps < descent.budget
    assert descent.sigma > 0.01 and set(descent.at_limit) == {1, 2}
    result = runner.invoke(app, ["region", str(arm), "--n", "300"])
    assert result.exit_code == 0, result.output
    assert "nearest singular configuration: none found within 200 steps (the descent stalled" in result.output
    assert "q2, q3 on a limit" in result.output


def test_a_redundant_descent_reaches_a_singularity():
    robot = load_robot("wam7")
    descent = descend(robot, np.radians([0, 45, 0, 45, 45, 5, 0]))
    assert descent.found
    assert numpy_sigma_min(robot.jacobian(descent.q[None, :]))[0] < SINGULAR_SIGMA


# -- 2. the Titan II's task region ------------------------------------------------------------

def test_titan_spans_the_configurations_generate_reaches(titan):
    robot, region, n, report = titan
    made = taskspace.generate(robot, region, np.random.default_rng(5).random((n, taskspace.draw_width(robot))))
    assert len(made.q) > 0.9 * n
    np.testing.assert_array_equal(report.draws.q, made.q)
    np.testing.assert_array_equal(report.span_lower, made.q.min(axis=0))
    np.testing.assert_array_equal(report.span_upper, made.q.max(axis=0))
    assert (report.draws.unreached, report.draws.off_branch) == (made.unreached, made.off_branch)
    assert len(report.draws.q) + report.draws.unreached + report.draws.off_branch == n
    np.testing.assert_array_equal(report.limit_lower, robot.lower)


def test_titan_conditioning_quantiles_match_numpy(titan):
    robot, region, n, report = titan
    jac = robot.jacobian(report.draws.q)
    sigma = numpy_sigma_min(jac)
    expected = np.quantile(sigma, [0.0, 0.01, 0.05, 0.5])
    np.testing.assert_allclose(list(report.sigma_quantiles.values()), expected, rtol=1e-12)
    assert list(report.sigma_quantiles) == ["min", "1%", "5%", "50%"]
    gram = jac @ jac.transpose(0, 2, 1) + 0.01 ** 2 * np.eye(6)
    pinv = jac.transpose(0, 2, 1) @ np.linalg.inv(gram)       # Jᵀ(JJᵀ + λ²I)⁻¹
    largest = np.abs(pinv).max(axis=(1, 2))
    np.testing.assert_allclose(list(report.pinv_quantiles.values()), np.quantile(largest, [0.5, 0.95, 0.99, 1.0]),
                               rtol=1e-9)


def test_titan_is_on_one_branch(titan):
    robot, region, n, report = titan
    reference_sign = np.sign(np.linalg.det(robot.jacobian(region.reference_q[None, :])[0]))
    signs = np.sign(np.linalg.det(robot.jacobian(report.draws.q)))
    assert report.branch.redundancy == 0
    assert report.branch.reference_sign == reference_sign != 0
    assert report.branch.same_share == 1.0 == np.mean(signs == reference_sign)


def test_titan_nearest_singular_configuration_is_singular(titan):
    robot, region, n, report = titan
    descent = report.singular.descent
    assert descent.found
    assert numpy_sigma_min(robot.jacobian(descent.q[None, :]))[0] < SINGULAR_SIGMA
    assert np.all(descent.q >= robot.lower - 1e-12) and np.all(descent.q <= robot.upper + 1e-12)


# -- 3. the command ---------------------------------------------------------------------------

def test_the_command_prints_the_figures_and_writes_a_png(tmp_path, planar):
    robot, region, report = planar
    figure = tmp_path / "region.png"
    args = ["region", "planar3r", "--region", PLANAR_REGION_TEXT, "--n", "5000", "--seed", "3", "--figure", str(figure)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    out = result.output
    assert f"kept {len(report.draws.q):,} of 5,000 draws" in out
    assert f"{report.draws.outside:,} outside the region" in out
    assert f"sigma_min(J): min {report.sigma_quantiles['min']:.4g}  1% {report.sigma_quantiles['1%']:.4g}" in out
    assert f"max|J†| at damping 0.01: 50% {report.pinv_quantiles['50%']:.4g}" in out
    assert f"{report.singular.distance_nearest:.4g} deg from the region's nearest configuration" in out
    assert "nearest singular configuration: [" in out and "the task is redundant by 1" in out
    span = np.degrees([report.span_lower[1], report.span_upper[1]])
    assert f"q2     deg   [{span[0]:.4g}, {span[1]:.4g}]" in out
    data = figure.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 10_000
    again = runner.invoke(app, [*args[:-1], str(tmp_path / "again.png")])
    assert again.exit_code == 0 and (tmp_path / "again.png").read_bytes() == data   # byte-stable


def test_the_command_reads_the_region_and_damping_from_params(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text(f"sample:\n  planar3r:\n    damping: 0.05\n    region: {PLANAR_REGION_TEXT}\n")
    result = runner.invoke(app, ["region", "planar3r", "--params", str(params), "--n", "500"])
    assert result.exit_code == 0, result.output
    assert f"working region from {params}: sample.planar3r.region: q2 in [0, 130]" in result.output
    assert "max|J†| at damping 0.05:" in result.output and "(bound 1/(2λ) = 10)" in result.output
    titan = runner.invoke(app, ["region", "titan2", "--n", "300", "--region",
                                "{reference_deg: [0, 60, -110, 30, 0, 0], radius: 12.0, cone_deg: 25.0}"])
    assert titan.exit_code == 0, titan.output
    assert "method task" in titan.output and "off the reference's branch" in titan.output
    assert "branch: det J at the reference is -; 100.00% of the configurations have the same sign" in titan.output


# -- 4. bad input -----------------------------------------------------------------------------

BAD = {
    "unknown robot": (["puma560"], "unknown robot 'puma560'"),
    "n zero": (["planar3r", "--n", "0"], "must be a whole number from 1 to"),
    "n too large": (["planar3r", "--n", "100000000"], "must be a whole number from 1 to"),
    "region YAML syntax": (["planar3r", "--region", "{radius: [1"], "--region"),
    "region unknown key": (["planar3r", "--region", "{bogus: 1}"], "unknown key(s) bogus"),
    "region negative radius": (["planar3r", "--region", "{radius: -1}"], "radius must be > 0"),
    "region not a mapping": (["planar3r", "--region", "[1, 2]"], "must be a mapping"),
    "missing params file": (["planar3r", "--params", "no/such/params.yaml"], "params"),
    "negative damping": (["planar3r", "--damping", "-1"], "damping"),
    "negative steps": (["planar3r", "--steps", "-1"], "--steps"),
    "negative seed": (["planar3r", "--seed", "-1"], "seed must be"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_line_and_exit_2(case, tmp_path):
    args, expected = BAD[case]
    result = runner.invoke(app, ["region", *args, "--figure", str(tmp_path / "f.png")])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    assert expected in lines[0]
    assert not (tmp_path / "f.png").exists()


def test_bad_input_through_the_real_program():
    done = subprocess.run([sys.executable, "-m", "ikpipe", "region", "planar3r", "--n", "0"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stdout == ""
    assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr
    assert "error:" in done.stderr and "--n" in done.stderr
