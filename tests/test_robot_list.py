"""One robot list: the keys of params.yaml's ``sample``; DVC itself expands every stage over them."""

import subprocess
import sys

import yaml

from conftest import REPO


def test_dvc_expands_every_stage_over_the_sample_keys_and_the_families():
    params = yaml.safe_load((REPO / "params.yaml").read_text(encoding="utf-8"))
    assert "robots" not in params                       # no second list to keep in step
    robots, families = list(params["sample"]), params["families"]
    listed = subprocess.run([sys.executable, "-m", "dvc", "stage", "list", "--name-only"], cwd=REPO, check=True,
                            capture_output=True, text=True).stdout.split()
    expected = {f"{stage}@{robot}" for stage in ("sample", "eval-dls", "export-dls") for robot in robots}
    expected |= {f"{stage}@{robot}-{family}" for stage in ("train", "eval", "export")
                 for robot in robots for family in families}
    expected |= {f"sim@{robot}-{family}" for robot in robots for family in params["sim"]["families"]}
    assert set(params["sim"]["families"]) <= set(families)
    assert set(listed) == expected | {"report"}
