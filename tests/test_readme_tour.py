"""The README's five-minute tour, run as written: its bash block, in a folder holding what the tour
reads from the project (params.yaml for the study's family defaults, docs/tour.yaml, the vendored
UR5), checked by what it writes."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def tour_block() -> str:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## A five-minute tour"):]
    return re.search(r"```bash\n(.*?)```", section, re.S)[1]


COMMAND_EXTRAS = {"sim": "sim", "sweep": "sweep"}
"""The ikpipe commands that need an optional extra of pyproject.toml (their third-party imports)."""


def test_the_readmes_study_install_holds_every_extra_the_study_runs():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    study = next(line for line in text.splitlines() if line.endswith("&& dvc repro"))
    spec = re.search(r"pip install -q -e '?([^' ]+)'?", study)[1]
    installed = set(re.fullmatch(r"\.(?:\[(.*)\])?", spec)[1].split(",")) if "[" in spec else set()
    commands = set(re.findall(r"ikpipe ([a-z-]+)", (REPO / "dvc.yaml").read_text(encoding="utf-8")))
    needed = {COMMAND_EXTRAS[c] for c in commands if c in COMMAND_EXTRAS}
    assert needed and needed <= installed, f"the study runs {sorted(commands)}; README installs {spec}"


def test_the_tour_block_runs_every_stage_on_one_arm():
    commands = [line.split()[1] for line in tour_block().splitlines() if line.startswith("ikpipe ")]
    assert commands == ["robot", "region", "sample", "train", "eval", "export", "export-dls"]


@pytest.mark.slow
def test_the_readme_tour_gives_a_dls_grade_verified_c_module(tmp_path):
    for name in ("params.yaml", "docs/tour.yaml", "tests/robots/ur5_robot.urdf"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(REPO / name, tmp_path / name)
    done = subprocess.run(["bash", "-euo", "pipefail", "-c", tour_block()], cwd=tmp_path, capture_output=True,
                          text=True, timeout=900,
                          env={**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{tmp_path / 'mlflow.db'}"})
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "nearest singular configuration" in done.stdout
    metrics = json.loads((tmp_path / "tour/rbf/eval/metrics.json").read_text())
    # a learned J† as good as the exact DLS it imitates, on the circle and on the random suite
    assert metrics["circle.open.outside_steps"] == 0
    assert metrics["circle.open.pos_err_max_ratio"] <= 1.1
    assert metrics["suite.open.pos_err_max_p95_ratio"] <= 1.1
    assert metrics["suite.closed.pos_err_max_p95_ratio"] <= 1.1
    for folder in ("tour/rbf/export/c", "tour/dls/c"):
        verification = json.loads((tmp_path / folder / "verification.json").read_text())
        assert {"ikpipe.c", "ikpipe.h"} <= set(verification["files"])
        assert all(check["max_relative_error"] <= 1e-9 for check in verification["checks"])
