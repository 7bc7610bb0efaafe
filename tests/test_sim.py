"""`ikpipe sim` and ikpipe.sim: MuJoCo's model of each arm against pinocchio, the simulator set-up against
the kinematic tracking of `ikpipe eval` (ideal servos), the servos against gravity, and the refusals."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from ikpipe.cli import app
from ikpipe.evaluation import trajectories
from ikpipe.evaluation.rollout import dls_predictor, track
from ikpipe.export import dls_c
from ikpipe.kinematics import load_robot
from ikpipe.urdf import chain_ends

mujoco = pytest.importorskip("mujoco")
from ikpipe.sim import CModule, ServoSettings, build_arm, simulate, summary  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
UR5 = Path(__file__).parent / "robots" / "ur5_robot.urdf"
runner = CliRunner()


def dls_module(robot, folder: Path, damping: float = 0.01) -> CModule:
    dls_c.generate(robot, damping).write(folder)
    return CModule(folder)


def wam_circle(duration: float):
    robot = load_robot("wam7")
    spec = yaml.safe_load((REPO / "params.yaml").read_text())["eval"]["trajectories"]["wam7"]["circle"]
    return robot, trajectories.build(robot, "circle", {**spec, "dt": 1e-3, "duration": duration})


def test_the_ur5_in_mujoco_has_pinocchios_poses_and_the_urdfs_masses():
    pin = pytest.importorskip("pinocchio")
    robot = load_robot(UR5, tip="tool0")
    arm = build_arm(robot, chain_ends(UR5, tip="tool0"))
    oracle = pin.buildModelFromUrdf(str(UR5))
    data = oracle.createData()
    tool = oracle.getFrameId("tool0")
    rng = np.random.default_rng(3)
    for q in rng.uniform(-np.pi, np.pi, (5, 6)):
        arm.data.qpos[arm.qpos] = q
        mujoco.mj_kinematics(arm.model, arm.data)
        pin.framesForwardKinematics(oracle, data, q)
        assert np.allclose(arm.tcp_pose(), data.oMf[tool].homogeneous, atol=1e-12)
    masses = {mujoco.mj_id2name(arm.model, mujoco.mjtObj.mjOBJ_BODY, b): arm.model.body_mass[b]
              for b in range(arm.model.nbody)}
    assert masses["upper_arm_link"] == pytest.approx(8.393) and masses["wrist_3_link"] == pytest.approx(0.1879)


def test_a_robot_file_gets_the_default_link_inertia():
    robot = load_robot("wam7")
    arm = build_arm(robot, link={"link_mass_kg": 2.5, "link_radius_m": 0.1})
    moving = [arm.model.jnt_bodyid[j] for j in range(arm.model.njnt)]
    assert np.allclose(arm.model.body_mass[moving], 2.5)
    assert np.allclose(arm.model.body_inertia[moving], 0.4 * 2.5 * 0.1 ** 2)


def test_ideal_servos_follow_the_kinematic_tracking_to_1e_6_of_the_path(tmp_path):
    robot, traj = wam_circle(2.0)
    module = dls_module(robot, tmp_path)
    settings = ServoSettings(servo="computed_torque", bandwidth_hz=1000.0, timestep_s=2e-5)
    arm = build_arm(robot, timestep=settings.timestep_s, gravity=False)
    simulated = simulate(robot, arm, module, traj, settings)
    kinematic = track(robot, dls_predictor(robot, 0.01), traj, mode="open")
    size = np.ptp(traj.x_d[:, :3], axis=0).max()
    gap = np.abs(simulated.tcp - robot.fk(kinematic.q)[:, :3, 3]).max()
    assert gap <= 1e-6 * size, gap / size
    assert np.abs(simulated.q - kinematic.q).max() < 1e-6


def test_soft_servos_lag_the_kinematic_tracking(tmp_path):
    """The same loop with 2 Hz servos under gravity cannot follow 1e-6 of the path: the loop is not a replay."""
    robot, traj = wam_circle(1.0)
    settings = ServoSettings(bandwidth_hz=2.0)
    arm = build_arm(robot, timestep=settings.timestep_s)
    simulated = simulate(robot, arm, dls_module(robot, tmp_path), traj, settings)
    kinematic = track(robot, dls_predictor(robot, 0.01), traj, mode="open")
    size = np.ptp(traj.x_d[:, :3], axis=0).max()
    assert np.abs(simulated.tcp - robot.fk(kinematic.q)[:, :3, 3]).max() > 1e-3 * size


def test_gravity_compensation_holds_the_ur5_still_with_pinocchios_gravity_torques(tmp_path):
    """PD with gravity compensation on a path that stands still: the UR5 (its URDF's masses) does not sag,
    and the servos' torques are the gravity torques pinocchio's RNEA computes for the same URDF."""
    pin = pytest.importorskip("pinocchio")
    robot = load_robot(UR5, tip="tool0")
    q0 = np.radians([0, -60, 90, -120, -90, 0])
    steps = 501
    pose = robot.fk(q0)[0]
    x_d = np.hstack([np.tile(pose[:3, 3], (steps, 1)), np.zeros((steps, 3))])
    traj = trajectories.Trajectory("hold", "hold", np.arange(steps) * 1e-3, x_d, np.zeros((steps, 6)), 1e-3, q0,
                                   np.tile(pose[:3, :3], (steps, 1, 1)))
    settings = ServoSettings()
    arm = build_arm(robot, chain_ends(UR5, tip="tool0"), timestep=settings.timestep_s)
    held = simulate(robot, arm, dls_module(robot, tmp_path), traj, settings)
    assert np.abs(held.q - q0).max() < 1e-9
    oracle = pin.buildModelFromUrdf(str(UR5))
    gravity = pin.computeGeneralizedGravity(oracle, oracle.createData(), q0)
    assert np.abs(gravity).max() > 10.0                       # the shoulder carries the arm
    assert np.allclose(arm.data.qfrc_applied[arm.dof], gravity, rtol=1e-6, atol=1e-6)


def test_summary_counts_misses_and_out_of_region_steps(tmp_path):
    robot, traj = wam_circle(0.2)
    settings = ServoSettings()
    simulated = simulate(robot, build_arm(robot), dls_module(robot, tmp_path), traj, settings)
    object.__setattr__(simulated, "compute_ns", np.array([10, 2_000_000] + [10] * (traj.steps - 2)))
    object.__setattr__(simulated, "status", np.array([0, 2, 1] + [0] * (traj.steps - 3)))
    figures = summary(simulated, settings.period)
    assert figures["deadline_misses"] == 1 and figures["out_of_region_steps"] == 2
    assert figures["pos_err_max"] == pytest.approx(simulated.position_error.max())


@pytest.mark.skipif(not hasattr(__import__("os"), "sched_setscheduler"), reason="Linux scheduler calls")
def test_the_loop_runs_under_the_real_time_scheduler_where_permitted_and_gives_it_back(tmp_path, monkeypatch):
    import os

    from ikpipe.sim import loop

    robot, traj = wam_circle(0.05)
    settings = ServoSettings()
    module = dls_module(robot, tmp_path)
    seen = []
    real = os.sched_setscheduler

    def recording(pid, policy, param):
        seen.append((policy, os.sched_getscheduler(0)))
        return real(pid, policy, param)

    before = (os.sched_getscheduler(0), os.sched_getparam(0))
    monkeypatch.setattr(loop.os, "sched_setscheduler", recording)
    monkeypatch.setattr(loop.os, "sched_getaffinity", lambda pid: {0, 1})
    try:
        granted = simulate(robot, build_arm(robot), module, traj, settings)
    except PermissionError:
        pytest.fail("a refused SCHED_FIFO must leave the loop on the default scheduler, not fail it")
    assert (os.sched_getscheduler(0), os.sched_getparam(0)) == before     # given back after the loop
    assert seen and seen[0][0] == os.SCHED_FIFO
    assert granted.scheduler in ("SCHED_FIFO", "default (SCHED_FIFO not permitted)")
    assert summary(granted, settings.period)["scheduler"] == granted.scheduler

    def refused(pid, policy, param):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(loop.os, "sched_setscheduler", refused)
    kept = simulate(robot, build_arm(robot), module, traj, settings)
    assert kept.scheduler == "default (SCHED_FIFO not permitted)"
    np.testing.assert_array_equal(kept.position_error, granted.position_error)   # the physics never depends on it
    monkeypatch.setattr(loop.os, "sched_getaffinity", lambda pid: {0})
    assert simulate(robot, build_arm(robot), module, traj, settings).scheduler.startswith("default (one CPU")


def sim_params(tmp_path: Path, **sim) -> Path:
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["sim"].update(sim)
    params["eval"]["trajectories"]["wam7"]["circle"]["duration"] = 0.5
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    return path


def test_the_command_writes_both_loops_and_their_ratios(tmp_path):
    robot = load_robot("wam7")
    dls_c.generate(robot, 0.01).write(tmp_path / "c")
    params = sim_params(tmp_path, paths=["circle"])
    result = runner.invoke(app, ["sim", "wam7", "dls", "--model", str(tmp_path / "c"), "--out", str(tmp_path / "out"),
                                 "--params", str(params)])
    assert result.exit_code == 0, result.output
    record = json.loads((tmp_path / "out" / "sim.json").read_text())
    circle = record["paths"]["circle"]
    assert circle["ratio"]["pos_err_max"] == pytest.approx(1.0, abs=1e-9)   # the DLS's C against itself
    assert circle["dls"]["steps"] == 501 and "compute_us_p99" not in circle["dls"]
    timing = json.loads((tmp_path / "out" / "timing.json").read_text())["circle"]
    assert timing["dls"]["compute_us_median"] <= timing["dls"]["compute_us_p99"] <= timing["dls"]["compute_us_max"]
    curve = (tmp_path / "out" / "curves" / "circle.csv").read_text().splitlines()
    assert curve[0] == "t,error_dls,error_dls" and len(curve) == 502
    table = np.loadtxt(tmp_path / "out" / "curves" / "circle.csv", delimiter=",", skiprows=1)
    assert table[1, 0] == 0.001 and table[:, 1].max() == circle["dls"]["pos_err_max"]
    assert re.search(r"circle: TCP error max \S+ m \(1× the DLS\)", result.output)
    first = (tmp_path / "out" / "sim.json").read_bytes()
    again = runner.invoke(app, ["sim", "wam7", "dls", "--model", str(tmp_path / "c"), "--out", str(tmp_path / "out"),
                                "--params", str(params)])
    assert again.exit_code == 0 and (tmp_path / "out" / "sim.json").read_bytes() == first   # same inputs, same bytes
    for stale in (tmp_path / "out").iterdir():   # dvc repro removes each output and leaves the folder
        shutil.rmtree(stale) if stale.is_dir() else stale.unlink()
    rerun = runner.invoke(app, ["sim", "wam7", "dls", "--model", str(tmp_path / "c"), "--out", str(tmp_path / "out"),
                                "--params", str(params)])
    assert rerun.exit_code == 0, rerun.output
    assert (tmp_path / "out" / "sim.json").read_bytes() == first
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")   # a folder ikpipe did not write is still refused
    refused = runner.invoke(app, ["sim", "wam7", "dls", "--model", str(tmp_path / "c"), "--out", str(tmp_path / "other"),
                                  "--params", str(params)])
    assert refused.exit_code == 2 and (tmp_path / "other" / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("case, message", [
    ("unknown robot", "robot"),
    ("no inertia", "has no <inertial>"),
    ("unstable gains", "params.yaml: sim: unstable gains: a servo bandwidth of 2000 Hz needs a physics step"),
    ("unknown key", "params.yaml: sim.servo_gain: unknown key; the keys are control_rate_hz, timestep_s,"),
    ("bad inertia", "params.yaml: sim.inertia: Input should be 'urdf' or 'default', got 'measured'"),
    ("bad gravity", "params.yaml: sim.gravity: Input should be a valid boolean, got 'no'"),
    ("bad rate", "params.yaml: sim.control_rate_hz: Input should be greater than 0, got -1"),
    ("bad delay", "params.yaml: sim.delay_steps: Input should be less than or equal to 1, got 2"),
    ("indivisible period", "sim: the control period 1/1000 s is not a whole number of physics steps of 0.0003 s"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, case, message):
    robot_arg, params = "wam7", sim_params(tmp_path, paths=["circle"])
    robot = load_robot("wam7")
    if case == "unknown robot":
        robot_arg = "no_such_robot"
    elif case == "no inertia":
        text = UR5.read_text()
        bare = re.sub(r"(<link name=\"forearm_link\">.*?)<inertial>.*?</inertial>", r"\1", text, flags=re.S)
        assert bare != text
        robot_arg = str(tmp_path / "bare.urdf")
        Path(robot_arg).write_text(bare)
        robot = load_robot(robot_arg, tip="tool0")
        doc = yaml.safe_load(params.read_text())
        doc["eval"]["trajectories"]["ur5"] = {"circle": {"radius": 0.05, "center_angle_deg": 0.0, "yaw_deg": 0.0,
                                                          "tilt_deg": 0.0, "duration": 0.2, "dt": 0.01,
                                                          "q0_deg": [0, -60, 90, -120, -90, 0]}}
        params.write_text(yaml.safe_dump(doc))
    elif case == "unstable gains":
        params = sim_params(tmp_path, paths=["circle"], bandwidth_hz=2000)
    elif case == "bad inertia":
        params = sim_params(tmp_path, paths=["circle"], inertia="measured")
    elif case == "bad gravity":
        params = sim_params(tmp_path, paths=["circle"], gravity="no")
    elif case == "bad rate":
        params = sim_params(tmp_path, paths=["circle"], control_rate_hz=-1)
    elif case == "bad delay":
        params = sim_params(tmp_path, paths=["circle"], delay_steps=2)
    elif case == "indivisible period":
        params = sim_params(tmp_path, paths=["circle"], timestep_s=0.0003)
    else:
        params = sim_params(tmp_path, paths=["circle"], servo_gain=3)
    dls_c.generate(robot, 0.01).write(tmp_path / "c")
    args = ["sim", robot_arg, "dls", "--model", str(tmp_path / "c"), "--out", str(tmp_path / "out"), "--params", str(params)]
    if case == "no inertia":
        args += ["--tip", "tool0"]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert message in " ".join(result.output.split()) and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1 or case in ("unknown robot", "no inertia")
    assert not (tmp_path / "out").exists()


def test_a_robot_declared_by_its_urdf_in_the_study_is_simulated_with_the_urdfs_inertias(tmp_path):
    converted = runner.invoke(app, ["robot", str(UR5), "--tip", "tool0", "--name", "ur5", "--out", str(tmp_path / "ur5.yaml")])
    assert converted.exit_code == 0, converted.output
    robot = load_robot(tmp_path / "ur5.yaml")
    dls_c.generate(robot, 0.01).write(tmp_path / "c")
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["urdf_robots"] = {"ur5": {"urdf": str(UR5), "tip": "tool0", "task": "x,y,z,wx,wy,wz", "length_unit": "m"}}
    params["eval"]["trajectories"]["ur5"] = {"circle": {"radius": 0.05, "center_angle_deg": 0.0, "yaw_deg": 0.0,
                                                        "tilt_deg": 0.0, "duration": 0.3, "dt": 0.01,
                                                        "q0_deg": [0, -60, 90, -120, -90, 0]}}
    params["sim"]["by_robot"] = {"ur5": {"paths": ["circle"]}}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    result = runner.invoke(app, ["sim", str(tmp_path / "ur5.yaml"), "dls", "--model", str(tmp_path / "c"),
                                 "--out", str(tmp_path / "out"), "--params", str(tmp_path / "params.yaml")])
    assert result.exit_code == 0, result.output
    record = json.loads((tmp_path / "out" / "sim.json").read_text())
    assert record["inertia"] == "urdf" and record["paths"]["circle"]["ratio"]["pos_err_max"] == pytest.approx(1.0)
