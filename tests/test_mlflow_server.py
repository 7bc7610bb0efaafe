"""MLflow's tracking server over a store that ikpipe made: the project folder (database, mlartifacts/)
moved elsewhere still serves its plots; experiments, runs, registered models, aliases and artifacts read
back through the server's REST API; and the runs table in a headless Chromium shows the headline metrics
(``-m slow``).

The store: planar3r, a tiny dataset, an MLP and a GRNN trained (the MLP registered) and evaluated with
plots against the DLS reference, on short trajectories and a two-path suite, and the report.
"""

from __future__ import annotations

import html
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path

import mlflow.pyfunc
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from conftest import STUDY_TRAJECTORIES, trajectories
from ikpipe.cli import app
from ikpipe.kinematics import load_robot
from ikpipe.models import load_model
from ikpipe.stages.ui import stop_server

PLANAR = load_robot("planar3r")
FAMILIES = ("grnn", "mlp")
HEADLINE = "suite_open_pos_err_max_p95_m"
"""planar3r's headline metric (its length unit is the metre), named here, not taken from the code."""
PLOT = "eval/plots/circle_open_pos_err.png"
SERVER_START_S = 90


def ikpipe(*args):
    result = CliRunner().invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, (args[:2], result.output)
    return result


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """Make the study in ``<tmp>/before/project``, then move that whole folder to ``<tmp>/after/project``;
    returns the moved folder (``mlflow.db``, ``mlartifacts/``, ``data/planar3r/``, ``reports/``)."""
    root = tmp_path_factory.mktemp("portable")
    folder = root / "before" / "project"
    data = folder / "data" / "planar3r"   # the study's layout, <data>/<robot>/<family>/eval
    data.mkdir(parents=True)
    (folder / "params.yaml").write_text(yaml.safe_dump({"eval": {
        "trajectories": trajectories({"planar3r": {name: {"duration": 0.25}
                                                   for name in STUDY_TRAJECTORIES["planar3r"]}}),
        "timing_repeats": 1, "timing_steps": 5, "suite": {"count": 2, "duration": 0.5}}}))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{folder / 'mlflow.db'}")
        ikpipe("sample", "planar3r", "--n", 150, "--seed", 2, "--out", data / "ds.h5")
        ikpipe("eval-dls", "planar3r", "--data", data / "ds.h5", "--out", data / "dls" / "eval", "--params",
               folder / "params.yaml", "--no-plots")
        for family, extra in (("mlp", ["--set", "hidden=[6]", "--set", "epochs=3", "--register", "planar3r-mlp"]),
                              ("grnn", [])):
            ikpipe("train", "planar3r", family, "--data", data / "ds.h5", "--out", data / family, *extra)
            ikpipe("eval", "planar3r", family, "--model", data / family / "model", "--data", data / "ds.h5",
                   "--out", data / family / "eval", "--reference", data / "dls" / "eval" / "reference.h5",
                   "--params", folder / "params.yaml")
        ikpipe("report", "--data-root", folder / "data", "--out", folder / "reports", "--mlflow")
    moved = root / "after" / "project"
    moved.parent.mkdir()
    shutil.move(folder, moved)
    return moved


def results(project: Path) -> Path:
    """The planar3r results folder of ``project`` (``<family>/eval``, ``<family>/model``)."""
    return project / "data" / "planar3r"


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def get(url: str, timeout: float = 30) -> bytes:
    with urllib.request.urlopen(url, timeout=timeout) as answer:
        assert answer.status == 200, url
        return answer.read()


def api(base: str, endpoint: str, **query) -> dict:
    return json.loads(get(f"{base}/api/2.0/mlflow/{endpoint}?{urllib.parse.urlencode(query)}"))


@pytest.fixture(scope="module")
def server(project, tmp_path_factory):
    """``mlflow server`` on 127.0.0.1 (a free port) over the moved project's store, as the README starts
    it; stopped (its whole process group, killed if it does not stop) however the tests end."""
    port = free_port()
    log = tmp_path_factory.mktemp("server") / "server.log"
    env = {k: v for k, v in os.environ.items() if not k.startswith("MLFLOW_")}
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "mlflow", "server", "--backend-store-uri", "sqlite:///mlflow.db",
             "--artifacts-destination", "./mlartifacts", "--host", "127.0.0.1", "--port", str(port),
             "--workers", "1"],
            cwd=project, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + SERVER_START_S
        while True:
            if proc.poll() is not None:
                pytest.fail(f"mlflow server exited with {proc.returncode}: {log.read_text()[-2000:]}")
            try:
                if get(f"{base}/health", timeout=2):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    pytest.fail(f"mlflow server did not answer within {SERVER_START_S} s: {log.read_text()[-2000:]}")
                time.sleep(0.5)
        yield base
    finally:
        stop_server(proc)


def runs_by_family(base: str) -> tuple[str, dict]:
    exp = api(base, "experiments/get-by-name", experiment_name="planar3r")["experiment"]
    found = json.loads(urllib.request.urlopen(urllib.request.Request(
        f"{base}/api/2.0/mlflow/runs/search", data=json.dumps({"experiment_ids": [exp["experiment_id"]]}).encode(),
        headers={"Content-Type": "application/json"}), timeout=30).read())["runs"]
    return exp["experiment_id"], {next(t["value"] for t in r["data"]["tags"] if t["key"] == "family"): r
                                  for r in found}


def metrics_of(run: dict) -> dict[str, float]:
    return {m["key"]: m["value"] for m in run["data"].get("metrics", [])}


def test_the_store_keeps_artifacts_in_the_proxied_store_not_at_an_absolute_path(project, server):
    exp = api(server, "experiments/get-by-name", experiment_name="planar3r")["experiment"]
    assert exp["artifact_location"] == "mlflow-artifacts:/planar3r"
    _, runs = runs_by_family(server)
    for family, run in runs.items():
        assert run["info"]["artifact_uri"] == f"mlflow-artifacts:/planar3r/{run['info']['run_id']}/artifacts", family
    assert not (project.parent.parent / "before" / "project").exists()   # nothing left where it was made


def test_a_plot_of_the_moved_project_comes_back_through_the_server_byte_for_byte(project, server):
    _, runs = runs_by_family(server)
    run_id = runs["mlp"]["info"]["run_id"]
    want = (results(project) / "mlp" / PLOT).read_bytes()
    assert want.startswith(b"\x89PNG")
    listed = api(server, "artifacts/list", run_id=run_id, path="eval/plots")
    assert PLOT in {f["path"] for f in listed["files"]}
    got = get(f"{server}/get-artifact?{urllib.parse.urlencode({'path': PLOT, 'run_uuid': run_id})}")
    assert got == want
    proxied = f"{server}/api/2.0/mlflow-artifacts/artifacts/planar3r/{run_id}/artifacts/{PLOT}"
    assert get(proxied) == want


def test_the_position_error_plots_are_logged_flat_as_images_for_side_by_side_comparison(project, server):
    _, runs = runs_by_family(server)
    plots = sorted(p.stem for p in (results(project) / "mlp" / "eval" / "plots").glob("*_pos_err.png"))
    assert "circle_closed_pos_err" in plots
    for family in FAMILIES:
        listed = api(server, "artifacts/list", run_id=runs[family]["info"]["run_id"], path="images")["files"]
        keys = sorted({Path(f["path"]).name.split("+step+")[0] for f in listed if f["path"].endswith(".png")})
        assert keys == plots, family


def test_experiments_runs_and_headline_metrics_read_back_through_the_rest_api(project, server):
    names = {e["name"] for e in json.loads(urllib.request.urlopen(urllib.request.Request(
        f"{server}/api/2.0/mlflow/experiments/search", data=json.dumps({"max_results": 10}).encode(),
        headers={"Content-Type": "application/json"}), timeout=30).read())["experiments"]}
    assert "planar3r" in names
    _, runs = runs_by_family(server)
    assert sorted(runs) == ["dls", "grnn", "mlp", "report"]
    for family in FAMILIES:
        assert runs[family]["info"]["status"] == "FINISHED"
        written = json.loads((results(project) / family / "eval" / "metrics.json").read_text())
        metrics = metrics_of(runs[family])
        assert metrics[HEADLINE] == pytest.approx(written["suite.open.pos_err_max_p95"], rel=1e-12)
        assert metrics["circle_closed_pos_err_max_m"] == pytest.approx(written["circle.closed.pos_err_max"],
                                                                       rel=1e-12)
    assert metrics_of(runs["dls"])[HEADLINE] == pytest.approx(
        json.loads((results(project) / "mlp" / "eval" / "metrics.json").read_text())["suite.open.dls_pos_err_max_p95"],
        rel=1e-12)


def test_the_report_is_logged_to_mlflow(project, server):
    _, runs = runs_by_family(server)
    run_id = runs["report"]["info"]["run_id"]
    for name in ("report.md", "families.png", "summary.json"):
        got = get(f"{server}/get-artifact?{urllib.parse.urlencode({'path': f'report/{name}', 'run_uuid': run_id})}")
        assert got == (project / "reports" / name).read_bytes(), name
    assert "## " in (project / "reports" / "report.md").read_text()


def test_the_registered_model_reads_back_through_the_rest_api(server):
    _, runs = runs_by_family(server)
    model = api(server, "registered-models/get", name="planar3r-mlp")["registered_model"]
    versions = api(server, "registered-models/get-latest-versions", name="planar3r-mlp")["model_versions"]
    assert model["name"] == "planar3r-mlp" and [v["version"] for v in versions] == ["1"]
    assert versions[0]["run_id"] == runs["mlp"]["info"]["run_id"]


def test_promote_gives_the_best_model_the_alias_and_models_name_at_alias_loads_it(project, server, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{project / 'mlflow.db'}")
    p95 = {f: json.loads((results(project) / f / "eval" / "metrics.json").read_text())["suite.open.pos_err_max_p95"]
           for f in FAMILIES}
    best = min(p95, key=p95.get)
    assert p95[best] < max(p95.values())    # the two families differ, so the choice means something
    env = {**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{project / 'mlflow.db'}"}
    result = subprocess.run([sys.executable, "-m", "ikpipe", "promote", "planar3r", "--alias", "best", "--name",
                             "planar3r-best"], env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert f"planar3r {best} " in " ".join(result.stderr.split())
    assert "warning" not in (result.stdout + result.stderr).lower(), result.stderr   # as a user sees it
    alias = api(server, "registered-models/alias", name="planar3r-best", alias="best")["model_version"]
    described = api(server, "registered-models/get", name="planar3r-best")["registered_model"]["description"]
    for fact in ("planar3r", PLANAR.kinematics_hash[:12], "working region: ", f"the {best} model",
                 f"{p95[best]:.3g} m"):
        assert fact in described, (fact, described)
    _, runs = runs_by_family(server)
    assert alias["run_id"] == runs[best]["info"]["run_id"]
    q = np.random.default_rng(5).uniform(PLANAR.lower, PLANAR.upper, (30, PLANAR.dof))
    got = mlflow.pyfunc.load_model("models:/planar3r-best@best").predict(q)
    assert np.max(np.abs(got - load_model(results(project) / best / "model").predict(q))) <= 1e-12
    again = ikpipe("promote", "planar3r", "--alias", "best", "--name", "planar3r-best")   # no second version
    assert "is version 1:" in again.output


def test_promote_without_an_evaluated_model_says_what_to_run(project, tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    result = CliRunner().invoke(app, ["promote", "planar3r"])
    assert result.exit_code == 2
    assert "no evaluated model of planar3r" in result.output and "does not exist" in result.output
    assert not (tmp_path / "mlflow.db").exists()
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{project / 'mlflow.db'}")
    result = CliRunner().invoke(app, ["promote", "titan2"])   # a store without that robot's experiment
    assert result.exit_code == 2
    assert "no evaluated model of titan2" in result.output and "ikpipe eval" in result.output


CHROMIUM = shutil.which("chromium")
BROWSER_BUDGET_MS = 20000
"""Virtual time Chromium gives the MLflow UI (a React app fetching the runs) before dumping the page."""


def page_text(url: str) -> str:
    """The text of ``url`` as headless Chromium renders it (``--dump-dom``; a window wide enough for every
    column, as the table renders only the columns in view), tags stripped; Chromium and
    its helper processes are stopped however it ends."""
    proc = subprocess.Popen([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--window-size=6000,1000",
                             f"--virtual-time-budget={BROWSER_BUDGET_MS}", "--dump-dom", url],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        dom, _ = proc.communicate(timeout=180)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    text = dom.decode("utf-8", "replace")
    for pattern in (r"<script.*?</script>", r"<style.*?</style>", r"<[^>]+>"):
        text = re.sub(pattern, " ", text, flags=re.S)
    return html.unescape(" ".join(text.split()))


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)")
def test_the_readme_runs_table_shows_the_headline_metrics_best_first_in_a_browser(project, server):
    exp_id, _ = runs_by_family(server)
    text = page_text(f"{server}/#/experiments/{exp_id}/runs?viewStateShareKey=ikpipe&workflowType=machine_learning")
    for name in (HEADLINE, "suite_open_pos_err_max_p95_ratio_to_dls", "suite_closed_pos_err_max_p95_m",
                 "circle_open_pos_err_max_m", "step_time_us"):
        assert name in text, name
    assert f"Sort: {HEADLINE}" in text
    written = {f: json.loads((results(project) / f / "eval" / "metrics.json").read_text()) for f in FAMILIES}
    p95 = {f: written[f]["suite.open.pos_err_max_p95"] for f in FAMILIES} | {
        "dls": written["mlp"]["suite.open.dls_pos_err_max_p95"]}
    rows = sorted(p95, key=lambda family: text.index(f"planar3r-{family}"))
    assert rows == sorted(p95, key=p95.get)    # best first


@pytest.fixture(scope="module")
def ui(project, tmp_path_factory):
    """``ikpipe ui --no-browser`` over the moved project's store on a free port, as a user starts it:
    the links it prints (``{"experiments": URL, "planar3r": URL}``); stopped however the tests end."""
    log = tmp_path_factory.mktemp("ui") / "ui.log"
    env = {k: v for k, v in os.environ.items() if not k.startswith("MLFLOW_")}
    with open(log, "wb") as err:
        proc = subprocess.Popen([sys.executable, "-m", "ikpipe", "ui", "--no-browser", "--port", str(free_port())],
                                cwd=project, env=env, stdout=subprocess.PIPE, stderr=err, text=True,
                                start_new_session=True)
    try:
        links, deadline = {}, time.monotonic() + SERVER_START_S
        while "planar3r" not in links:
            line = proc.stdout.readline()
            if not line or time.monotonic() > deadline:
                pytest.fail(f"ikpipe ui printed no link for planar3r: {links} {log.read_text()[-2000:]}")
            name, _, url = line.strip().partition(": ")
            links[name] = url
        yield links
    finally:
        stop_server(proc)


def grid_rows(page) -> list[str]:
    """The rows of the grid on ``page`` top to bottom, each the text of its cells in every column group
    (the grid splits a row into pinned and scrolling parts, joined here by its row index)."""
    parts: dict[int, list[str]] = {}
    rows = page.locator("[role=row][row-index]")
    for i in range(rows.count()):
        row = rows.nth(i)
        parts.setdefault(int(row.get_attribute("row-index")), []).append(" ".join(row.inner_text().split()))
    return [" ".join(parts[i]) for i in sorted(parts)]


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)")
def test_from_the_printed_experiment_list_a_click_opens_the_ranked_runs_and_the_models_tab_ranks_them(project, ui):
    from playwright.sync_api import sync_playwright

    written = {f: json.loads((results(project) / f / "eval" / "metrics.json").read_text()) for f in FAMILIES}
    p95 = {f: written[f]["suite.open.pos_err_max_p95"] for f in FAMILIES} | {
        "dls": written["mlp"]["suite.open.dls_pos_err_max_p95"]}
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:   # a new browser profile: no workflow chosen, as for a first-time user
            page = browser.new_page(viewport={"width": 6000, "height": 1000})
            page.goto(ui["experiments"])
            page.get_by_role("link", name="planar3r", exact=True).click()
            page.get_by_text(f"Sort: {HEADLINE}").wait_for(timeout=BROWSER_BUDGET_MS * 3)
            assert "/runs?" in page.url and "workflowType=machine_learning" in page.url
            page.get_by_text("planar3r-dls").first.wait_for(timeout=BROWSER_BUDGET_MS)
            rows = [row for row in grid_rows(page) if "planar3r-report " not in row + " "]   # the report's run
            names = [next((f for f in p95 if f"planar3r-{f} " in row + " "), row) for row in rows]
            assert names == sorted(p95, key=p95.get), rows      # best first, the DLS among them
            dls_row = rows[names.index("dls")].split()
            assert "true" in dls_row and dls_row.count("1") >= 3, dls_row   # marked, and its ratios are 1
            page.get_by_role("link", name="Models", exact=True).first.click()
            page.get_by_text("planar3r-grnn").first.wait_for(timeout=BROWSER_BUDGET_MS * 3)
            page.get_by_text(HEADLINE).first.wait_for(timeout=BROWSER_BUDGET_MS)
            models = grid_rows(page)
            for family in FAMILIES:   # each family's model by its name, with its headline figure
                row = next(r for r in models if f"planar3r-{family} " in r + " " and "onnx" not in r)
                assert repr(p95[family]) in row.split(), (family, row)
        finally:
            browser.close()


def test_every_familys_logged_model_carries_the_evaluations_headline_metrics(project, server):
    exp_id, runs = runs_by_family(server)
    found = json.loads(urllib.request.urlopen(urllib.request.Request(
        f"{server}/api/2.0/mlflow/logged-models/search", data=json.dumps({"experiment_ids": [exp_id]}).encode(),
        headers={"Content-Type": "application/json"}), timeout=30).read())["models"]
    by_name = {m["info"]["name"]: m for m in found}
    assert sorted(by_name) == [f"planar3r-{f}" for f in FAMILIES]
    for family in FAMILIES:
        model = by_name[f"planar3r-{family}"]
        assert model["info"]["source_run_id"] == runs[family]["info"]["run_id"]
        linked = {m["key"]: m["value"] for m in model["data"]["metrics"]}
        written = json.loads((results(project) / family / "eval" / "metrics.json").read_text())
        timing = json.loads((results(project) / family / "eval" / "timing.json").read_text())
        want = {f"{name}_{loop}_pos_err_max_m": written[f"{name}.{loop}.pos_err_max"]
                for name in STUDY_TRAJECTORIES["planar3r"] for loop in ("open", "closed")}
        for loop in ("open", "closed"):
            want[f"suite_{loop}_pos_err_max_p95_m"] = written[f"suite.{loop}.pos_err_max_p95"]
            want[f"suite_{loop}_pos_err_max_p95_ratio_to_dls"] = written[f"suite.{loop}.pos_err_max_p95_ratio"]
        want["step_time_us"] = float(np.median([timing[f"{n}.time.model_us"] for n in STUDY_TRAJECTORIES["planar3r"]]))
        for name, value in want.items():
            assert linked[name] == pytest.approx(value, rel=1e-12), (family, name)


def test_the_study_store_has_no_default_experiment_and_its_runs_tags_are_filters(project, server):
    names = [e["name"] for e in api(server, "experiments/search", max_results=100)["experiments"]]
    assert names == ["planar3r"]            # MLflow's empty Default experiment is gone
    _, runs = runs_by_family(server)
    for family, run in ((f, runs[f]) for f in (*FAMILIES, "dls")):
        tags = {t["key"]: t["value"] for t in run["data"]["tags"] if not t["key"].startswith("mlflow.")}
        assert {"git_commit", "robot", "family", "kinematics_hash", "region"} <= set(tags), (family, tags)
        assert set(tags) - {"git_commit", "robot", "family", "kinematics_hash", "region", "yardstick"} == set(), tags
        assert tags["kinematics_hash"] == PLANAR.kinematics_hash
        assert (tags.get("yardstick") == "true") == (family == "dls")


@pytest.mark.parametrize("alias", ["latest", "v2", "7", "my best", ""])
def test_promote_refuses_an_alias_mlflow_cannot_take_before_touching_the_store(alias, tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path / 'mlflow.db'}")
    result = CliRunner().invoke(app, ["promote", "planar3r", "--alias", alias])
    assert result.exit_code == 2
    assert "cannot name an alias" in result.output and "e.g. best" in result.output
    assert not (tmp_path / "mlflow.db").exists()
