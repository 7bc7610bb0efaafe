"""torch is optional: the default study's commands run in an interpreter where torch cannot be
imported, and only the MLP's Adam trainer asks for it (exit 2, saying how to install it)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import yaml

NO_TORCH = """
import importlib.abc, json, sys

attempts = []

class NoTorch(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            attempts.append(name)
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, NoTorch())
sys.argv = ["ikpipe", *json.loads(sys.argv[1])]
from ikpipe.cli import run
try:
    run()
finally:
    print("TORCH_IMPORTS", json.dumps(attempts))
"""


def without_torch(args: list, cwd) -> tuple[int, str, list]:
    """Run ``ikpipe ARGS`` in a fresh interpreter that cannot import torch: (exit code, output, the
    torch modules it tried to import)."""
    env = {**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{cwd}/mlflow.db"}
    done = subprocess.run([sys.executable, "-c", NO_TORCH, json.dumps([str(a) for a in args])], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)
    tail = done.stdout.rsplit("TORCH_IMPORTS ", 1)
    return done.returncode, done.stdout + done.stderr, json.loads(tail[1]) if len(tail) == 2 else ["<no report>"]


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    root = tmp_path_factory.mktemp("no_torch")
    short = {"trajectories": {"planar3r": {"circle": {"radius": 0.3, "center_angle_deg": 0.0, "yaw_deg": 0.0,
                                                      "tilt_deg": 0.0, "duration": 0.5, "dt": 0.01}}},
             "timing_repeats": 1, "timing_steps": 5, "suite": {"count": 2, "duration": 0.5}}
    (root / "params.yaml").write_text(yaml.safe_dump({
        "train": {"mlp": {"trainer": "lm", "hidden": [4], "epochs": 2}}, "eval": short,
        "export": {"mlp": {"formats": "text,c"}}}))
    return root


def test_sample_train_eval_and_export_run_without_torch(work):
    steps = [["sample", "planar3r", "--n", 300, "--out", "ds.h5", "--seed", 0],
             ["train", "planar3r", "mlp", "--data", "ds.h5", "--out", "mlp", "--params", "params.yaml"],
             ["eval", "planar3r", "mlp", "--model", "mlp/model", "--data", "ds.h5", "--out", "mlp/eval",
              "--params", "params.yaml", "--no-plots"],
             ["export", "planar3r", "mlp", "--model", "mlp/model", "--out", "mlp/export", "--params", "params.yaml"]]
    for args in steps:
        code, output, attempts = without_torch(args, work)
        assert code == 0, f"ikpipe {args[0]} failed without torch:\n{output[-3000:]}"
        assert attempts == [], f"ikpipe {args[0]} tried to import {attempts}"
    metrics = json.loads((work / "mlp" / "eval" / "metrics.json").read_text())
    assert metrics["circle.open.pos_err_max"] > 0
    assert (work / "mlp" / "export" / "c").is_dir()


def test_the_adam_trainer_without_torch_exits_2_saying_how_to_install_it(work):
    if not (work / "ds.h5").exists():
        assert without_torch(["sample", "planar3r", "--n", 300, "--out", "ds.h5", "--seed", 0], work)[0] == 0
    code, output, attempts = without_torch(["train", "planar3r", "mlp", "--data", "ds.h5", "--out", "adam",
                                            "--params", "params.yaml", "--set", "trainer=adam"], work)
    assert code == 2, output[-3000:]
    assert "torch==2.13.0" in output and "ikpipe[adam]" in output and "Traceback" not in output
    assert attempts == ["torch"]
    assert not (work / "adam" / "model").exists()
