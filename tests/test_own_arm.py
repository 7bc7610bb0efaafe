"""Your own arm, end to end as the README tells a user: a public URDF (the UR5 vendored in
tests/robots/ with its licence) declared in params.yaml with a task region (a reference posture, a
TCP ball and a tool cone; no joint box, no per-robot model settings), then `dvc repro` in a git copy
of the project: robot file → sample → train → DLS reference → eval → C export → report."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from ikpipe.kinematics import load_robot

REPO = Path(__file__).resolve().parents[1]
UR5 = Path(__file__).parent / "robots" / "ur5_robot.urdf"
REFERENCE_DEG = [0, -60, 90, -120, -90, 0]

pin = pytest.importorskip("pinocchio")


@pytest.mark.slow
def test_a_public_urdf_arm_runs_the_whole_study_through_dvc(tmp_path):
    project = tmp_path / "project"
    shutil.copytree(REPO / "ikpipe", project / "ikpipe", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(REPO / "runs", project / "runs")
    for name in ("dvc.yaml", "params.yaml"):
        shutil.copy(REPO / name, project / name)
    (project / "robots").mkdir()
    shutil.copy(UR5, project / "robots" / "ur5.urdf")
    params = yaml.safe_load((project / "params.yaml").read_text())
    params["families"] = ["grnn"]
    params["urdf_robots"] = {"ur5": {"urdf": "robots/ur5.urdf", "base": "base_link", "tip": "tool0",
                                     "task": "x,y,z,wx,wy,wz", "length_unit": "m"}}
    params["sample"] = {"ur5": {"n": 800, "seed": 0, "damping": 0.01, "sampler": "uniform", "split": "0.7,0.15,0.15",
                                "region": {"reference_deg": REFERENCE_DEG, "radius": 0.14, "cone_deg": 25.0}}}
    params["eval"]["trajectories"] = {"ur5": {"circle": {
        "radius": 0.05, "center_angle_deg": 0.0, "yaw_deg": 0.0, "tilt_deg": 0.0, "duration": 2.0, "dt": 0.01,
        "q0_deg": REFERENCE_DEG}}}
    params["eval"]["timing_repeats"] = 1
    params["eval"]["suite"] = {"count": 4, "seed": 0, "duration": 2.0,
                               "by_robot": {"ur5": {"dt": 0.01, "amplitude": 0.05, "speed": 0.05}}}
    params["sim"].update(families=["grnn"], by_robot={"ur5": {"paths": ["circle"]}})
    (project / "params.yaml").write_text(yaml.safe_dump(params))

    def run(*args):
        done = subprocess.run(args, cwd=project, capture_output=True, text=True, timeout=600,
                              env={**os.environ, "PYTHONPATH": str(project),
                                   "MLFLOW_TRACKING_URI": f"sqlite:///{project / 'mlflow.db'}"})
        assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
        return done.stdout

    run("git", "init", "-q")
    run("dvc", "init", "-q")
    log = run("dvc", "repro")
    for stage in ("robot@ur5", "sample@ur5", "train@ur5-grnn", "eval-dls@ur5", "eval@ur5-grnn",
                  "export@ur5-grnn", "export-dls@ur5", "sim@ur5-grnn", "report"):
        assert f"Running stage '{stage}'" in log, stage

    robot = load_robot(project / "ikpipe" / "robots" / "ur5.yaml")
    import h5py
    with h5py.File(project / "data" / "ur5" / "dataset.h5") as f:
        assert json.loads(f.attrs["region"])["method"] == "task"
        assert f.attrs["region_acceptance"] > 0.9
        q = np.concatenate([f[f"{split}/q"][()] for split in ("train", "val", "test")])
    assert len(q) == 800 and np.all(robot.upper - robot.lower >= 2 * np.pi - 1e-9)   # ±180° or more: no box
    metrics = json.loads((project / "data" / "ur5" / "grnn" / "eval" / "metrics.json").read_text())
    assert metrics["suite.paths"] == 4 and metrics["circle.open.outside_steps"] == 0
    assert metrics["circle.open.dls_outside_steps"] == 0
    # a learned J† from 560 training samples and no per-robot setting: near the exact DLS (1.07x, 2.7x measured)
    assert metrics["circle.open.pos_err_max_ratio"] < 3 and metrics["suite.open.pos_err_max_p95_ratio"] < 6
    verification = json.loads((project / "data" / "ur5" / "grnn" / "export" / "c" / "verification.json").read_text())
    assert all(check["max_relative_error"] <= 1e-12 for check in verification["checks"])
    sim = json.loads((project / "data" / "ur5" / "grnn" / "sim" / "sim.json").read_text())
    assert sim["inertia"] == "urdf" and sim["paths"]["circle"]["grnn"]["steps"] == 2001   # the URDF's masses, 1 kHz
    assert 0 < sim["paths"]["circle"]["ratio"]["pos_err_max"] < 10
    report = (project / "reports" / "report.md").read_text()
    assert "ur5" in report and "grnn" in report and "| ur5 | grnn | circle |" in report
