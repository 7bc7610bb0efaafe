"""`ikpipe report`: Table 6-3 / 6-4 layouts with the thesis' values beside ours."""

import json

from typer.testing import CliRunner

from ikpipe.cli import app
from ikpipe.stages.report import build_report, collect, write_report


def write_eval(root, robot, family, metrics, timing=None, unit="m"):
    folder = root / robot / family / "eval"
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps(metrics))
    (folder / "timing.json").write_text(json.dumps(timing or {}))
    (folder / "eval.json").write_text(json.dumps({"length_unit": unit}))


def errors(traj, pinv, qdot, vel, pos, closed, ratio):
    return {f"{traj}.open.pinv_err_max": pinv, f"{traj}.open.qdot_err_max": qdot,
            f"{traj}.open.vel_err_max": vel, f"{traj}.open.pos_err_max": pos,
            f"{traj}.open.pos_err_max_ratio": ratio, f"{traj}.closed.pos_err_max": closed,
            f"{traj}.open.clamps": 0, f"{traj}.closed.clamps": 0}


def timing(traj, model, svd, chol, steps):
    return {f"{traj}.time.model_us": model, f"{traj}.time.svd_us": svd, f"{traj}.time.chol_us": chol,
            f"{traj}.time.model_total_ms": model * steps / 1e3, f"{traj}.time.svd_total_ms": svd * steps / 1e3,
            f"{traj}.time.chol_total_ms": chol * steps / 1e3, f"{traj}.time.svd_over_model": svd / model}


def suite(open_p95, open_ratio, closed_p95, closed_ratio, outside=(0, 0)):
    return {"suite.paths": 24, "suite.dropped": 3, "suite.open.pos_err_max_p95": open_p95,
            "suite.open.pos_err_max_p95_ratio": open_ratio, "suite.closed.pos_err_max_p95": closed_p95,
            "suite.closed.pos_err_max_p95_ratio": closed_ratio, "suite.open.outside_steps": outside[0],
            "suite.closed.outside_steps": outside[1], "suite.open.clamps": 0, "suite.closed.clamps": 2}


def make_data(root):
    write_eval(root, "planar3r", "mlp", errors("circle", 0.0042, 3.1e-5, 6.6e-5, 0.0123, 0.0015, 1.05))
    write_eval(root, "planar3r", "dls", errors("circle", 0.0, 0.0, 1.7e-5, 0.0117, 7e-5, 1.0))
    titan = {**errors("path3d", 0.021, 2.2e-4, 0.0071, 0.111, 0.0093, 1.2), "path3d.open.pinv_lin_err_max": 0.004,
             "path3d.closed.pos_err_max_ratio": 1.05, "path3d.open.outside_steps": 7,
             "path3d.closed.outside_steps": 0, **suite(0.09, 1.08, 0.008, 1.3, (12, 1))}
    write_eval(root, "titan2", "mlp", titan, timing("path3d", 40.0, 230.0, 500.0, 4001), unit="inch")
    write_eval(root, "titan2", "rbf", {**errors("path3d", 0.5, 0.01, 0.1, 0.4, 0.05, 4.0)}, unit="inch")
    write_eval(root, "titan2", "grnn", {**errors("path3d", 0.5, 0.01, 0.1, 0.6, 0.05, 6.0)}, unit="inch")


def test_report_puts_thesis_values_beside_ours(tmp_path):
    make_data(tmp_path)
    entries = collect(tmp_path)
    assert [(e["robot"], e["family"]) for e in entries] == [("planar3r", "dls"), ("planar3r", "mlp"),
                                                            ("titan2", "grnn"), ("titan2", "mlp"), ("titan2", "rbf")]
    text = build_report(entries)
    mlp_row = next(line for line in text.splitlines() if line.startswith("| mlp | 0.0042"))
    # ours then the thesis' Table 6-3 MLP row, column by column
    assert "| 0.0042 | 0.005 | 3.1e-05 | 2.7e-05 | 6.6e-05 | 7e-05 | 0.0123 | 0.013 | 1.05 | 0.0015 | 0 |" in mlp_row
    assert "| 0.0015 | missed by 0.0005 m (1.50× the bound) |" in text
    titan_row = next(line for line in text.splitlines() if line.startswith("| mlp | 0.021"))
    assert "| 0.111 | 1.3 |" in titan_row and "| 0.0071 | 0.01 |" in titan_row
    # then: J† linear columns, suite p95 and ratio open and closed, out-of-region steps (path, suite)
    assert titan_row.endswith("| 1.2 | 0.0093 | 0 | 0.004 | 0.09 | 1.08 | 0.008 | 1.3 | 7/0 | 12/1 |")
    assert "only the J† columns of the linear task rows move the arm" in text
    assert "| titan2 | suite (24 paths, p95) | mlp | 0.09 | 1.08 | 0.008 | — | 0/2 |" in text
    timing_rows = [line for line in text.splitlines() if line.startswith("| conventional (SVD DLS)")]
    assert timing_rows[0] == "| conventional (SVD DLS) | 920.2 / 230 | 64 |"   # 230 µs × 4001 steps; thesis 64 ms
    assert "| mlp | 160 / 40 | 15.6 |" in text
    assert "mlp: path3d 5.75×" in text
    assert "| ≤ 1.1 | 1.05 | met |" in text                       # planar3r circle open / DLS
    assert "(`rectangle.open.pos_err_max_ratio`) | ≤ 1.1 | — | not evaluated |" in text
    assert "| titan2 | mlp | 3-D path open-loop position error / DLS's own (`path3d.open.pos_err_max_ratio`) " \
           "| ≤ 1.1 | 1.2 | missed by 0.1 (1.09× the bound) |" in text
    assert "(`path3d.closed.pos_err_max_ratio`) | ≤ 1.1 | 1.05 | met |" in text
    assert "(`suite.open.pos_err_max_p95_ratio`) | ≤ 1.1 | 1.08 | met |" in text
    assert "(`suite.closed.pos_err_max_p95_ratio`) | ≤ 1.1 | 1.3 | missed by 0.2 (1.18× the bound) |" in text
    assert "| titan2 | rbf | 3-D path open-loop position error / DLS's own (`path3d.open.pos_err_max_ratio`) " \
           "| ≤ 5 | 4 | met |" in text
    assert "| titan2 | grnn | 3-D path open-loop position error / DLS's own (`path3d.open.pos_err_max_ratio`) " \
           "| ≤ 5 | 6 | missed by 1 (1.20× the bound) |" in text
    assert "| titan2 | anfis | 3-D path open-loop position error / DLS's own (`path3d.open.pos_err_max_ratio`) " \
           "| ≤ 5 | — | not evaluated |" in text
    assert "| planar3r | grnn | rectangle closed-loop position error (`rectangle.closed.pos_err_max`) | ≤ 0.001 m " \
           "| — | not evaluated |" in text
    assert "titan2 families with 3-D path open-loop position error / DLS's own (`path3d.open.pos_err_max_ratio`) " \
           "≤ 1.5: 1 of 3 evaluated (mlp)." in text
    # each Table 6-3 maximum of the other families against a tenth of the thesis'
    assert "| planar3r | rbf | circle J† error, 1/10 of the thesis' 0.15 (`circle.open.pinv_err_max`) | ≤ 0.015 |" in text
    assert "| planar3r | anfis | circle position error, 1/10 of the thesis' 0.03 (`circle.open.pos_err_max`) " \
           "| ≤ 0.003 m | — | not evaluated |" in text


def test_report_gives_robots_beyond_the_thesis_a_section_and_targets(tmp_path):
    make_data(tmp_path)
    wam_mlp = {**errors("circle", 0.3, 0.01, 0.002, 0.0021, 0.0004, 3.9), "circle.closed.pos_err_max_ratio": 1.7,
               "circle.open.ori_err_max": 0.002, "circle.open.outside_steps": 5, "circle.closed.outside_steps": 0,
               **errors("teleop", 0.2, 0.01, 0.002, 0.0012, 0.0021, 12.5), "teleop.open.outside_steps": 1119,
               **suite(0.004, 2.5, 0.0003, 1.4)}
    write_eval(tmp_path, "wam7", "mlp", wam_mlp)
    write_eval(tmp_path, "wam7", "dls", {**errors("circle", 0.0, 0.0, 1e-4, 0.00054, 2e-5, 1.0),
                                         "circle.open.outside_steps": 0})
    text = build_report(collect(tmp_path))
    section = text[text.index("## wam7 (beyond the thesis' tables)"):text.index("## Model size")]
    assert "## planar3r (beyond" not in text and "## titan2 (beyond" not in text
    rows = [line for line in section.splitlines() if line.startswith("| ")]
    assert rows[0].startswith("| Family | Trajectory | open: max position (m) | open / DLS |")
    assert rows[1] == "| dls | circle | 0.00054 | 1 | 2e-05 | — | — | 0/0 | 0/— |"
    assert rows[2] == "| mlp | circle | 0.0021 | 3.9 | 0.0004 | 1.7 | 0.002 | 0/0 | 5/0 |"
    assert rows[3] == "| mlp | teleop | 0.0012 | 12.5 | 0.0021 | — | — | 0/0 | 1119/— |"   # counts in full
    assert rows[4] == "| mlp | suite (24 paths, p95) | 0.004 | 2.5 | 0.0003 | 1.4 | — | 0/2 | 0/0 |"
    assert "| wam7 | mlp | circle open-loop position error / DLS's own (`circle.open.pos_err_max_ratio`) " \
           "| ≤ 1.1 | 3.9 | missed by 2.8 (3.55× the bound) |" in text
    assert "| wam7 | mlp | suite closed-loop p95 position error / DLS's (`suite.closed.pos_err_max_p95_ratio`) " \
           "| ≤ 1.1 | 1.4 | missed by 0.3 (1.27× the bound) |" in text
    assert "| wam7 | grnn | suite open-loop p95 position error / DLS's (`suite.open.pos_err_max_p95_ratio`) " \
           "| ≤ 3 | — | not evaluated |" in text
    assert "| wam7 | dls | circle steps of the exact DLS outside the region (`circle.open.outside_steps`) " \
           "| ≤ 0 steps | 0 | met |" in text
    assert "| wam7 | dls | teleop steps of the exact DLS outside the region (`teleop.open.outside_steps`) " \
           "| ≤ 0 steps | — | not evaluated |" in text
    assert "(`teleop.closed.pos_err_max`) | ≤ 0.001 m | 0.0021 | missed by 0.0011 m (2.10× the bound) |" in text
    assert "| wam7 | mlp | path3d closed-loop position error (`path3d.closed.pos_err_max`) | ≤ 0.001 m | — " \
           "| not evaluated |" in text


def test_report_sets_the_thesis_run_beside_the_thesis_and_ours(tmp_path):
    make_data(tmp_path / "data")
    setup = tmp_path / "runs" / "thesis"
    write_eval(setup, "planar3r", "mlp", errors("circle", 0.0031, 2.5e-5, 5.1e-5, 0.0119, 0.0009, 1.02))
    write_eval(setup, "titan2", "mlp", errors("path3d", 0.07, 4e-4, 0.03, 0.5, 0.02, 38.0),
               timing("path3d", 100.0, 230.0, 500.0, 4001), unit="inch")
    paths = write_report(tmp_path / "data", tmp_path / "reports", thesis_setup_root=setup)
    text = paths[0].read_text()
    section = text[text.index("## The thesis' setup beside ikpipe's design"):text.index("## Model size")]
    assert f"`{setup.as_posix()}/<robot>/<family>/eval/metrics.json`" in section
    rows = [line for line in section.splitlines() if line.startswith("| mlp |")]
    # per metric: the thesis' Table 6-3 value, the thesis-setup run's, ours
    assert rows[0] == ("| mlp | 0.005 | 0.0031 | 0.0042 | 2.7e-05 | 2.5e-05 | 3.1e-05 | 7e-05 | 5.1e-05 | 6.6e-05 "
                       "| 0.013 | 0.0119 | 0.0123 | 1.02 | 1.05 |")
    assert rows[1] == ("| mlp | 0.03 | 0.07 | 0.021 | 0.00029 | 0.0004 | 0.00022 | 0.01 | 0.03 | 0.0071 "
                       "| 1.3 | 0.5 | 0.111 | 38 | 1.2 |")
    # Table 6-4's ratio 64 / 15.6 ms beside 230 / 100 µs (the thesis-setup run) and 230 / 40 µs (ours)
    assert rows[2] == "| mlp | 4.1 | 2.3 | 5.75 |"
    assert "| rbf | — | — | 0.4 | — | — | 0.4 |" not in section and "| rbf | 0.15 | — | — |" in section
    assert "## The thesis' setup" not in write_report(tmp_path / "data", tmp_path / "r2")[0].read_text()
    res = CliRunner().invoke(app, ["report", "--data-root", str(tmp_path / "data"), "--out", str(tmp_path / "r3"),
                                   "--thesis-setup", str(tmp_path / "nowhere")])
    assert res.exit_code == 2 and "is not a folder" in res.output and not (tmp_path / "r3").exists()


def test_write_report_and_cli(tmp_path):
    make_data(tmp_path / "data")
    paths = write_report(tmp_path / "data", tmp_path / "reports")
    assert [p.name for p in paths] == ["report.md", "summary.json", "families.png"]
    assert (tmp_path / "reports" / "families.png").read_bytes()[:4] == b"\x89PNG"
    summary = json.loads((tmp_path / "reports" / "summary.json").read_text())
    assert summary["titan2/mlp"]["path3d.time.svd_us"] == 230.0
    res = CliRunner().invoke(app, ["report", "--data-root", str(tmp_path / "data"), "--out", str(tmp_path / "r2")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "r2" / "report.md").read_text() == (tmp_path / "reports" / "report.md").read_text()


def test_report_without_evaluations_exits_2(tmp_path):
    res = CliRunner().invoke(app, ["report", "--data-root", str(tmp_path), "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "run `ikpipe eval` first" in " ".join(res.output.split())
    assert not (tmp_path / "r").exists()


def test_model_size_counts_stored_numbers_neurons_and_systems(tmp_path):
    import json

    import numpy as np

    from ikpipe.stages.report import model_size

    model = tmp_path / "rbf" / "model"
    model.mkdir(parents=True)
    np.savez(model / "arrays.npz", centres=np.zeros((40, 3)), weights=np.zeros((40, 6)), bias=np.zeros(6))
    (tmp_path / "rbf" / "train_metrics.json").write_text(json.dumps({"groups": [{"neurons": 40}, {"neurons": 2}]}))
    assert model_size(model) == {"values": 40 * 3 + 40 * 6 + 6, "neurons": 42, "systems": None}
    fuzzy = tmp_path / "anfis" / "model"
    fuzzy.mkdir(parents=True)
    (tmp_path / "anfis" / "train_metrics.json").write_text(json.dumps({"groups": [{"systems": [{}, {}, {}]}]}))
    assert model_size(fuzzy) == {"values": None, "neurons": None, "systems": 3}


def table_rows(page: str, heading: str) -> dict[str, dict[str, str]]:
    """The Markdown table under ``heading`` of ``page``: family → column header → cell."""
    lines = page[page.index(heading):].splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| "))
    header = [cell.strip() for cell in lines[start].strip("|").split("|")]
    rows = {}
    for line in lines[start + 2:]:
        if not line.startswith("| "):
            break
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        rows[cells[0]] = dict(zip(header, cells))
    return rows


def test_the_docs_results_page_is_the_report_and_its_figures_are_the_evaluations(tmp_path):
    make_data(tmp_path / "data")
    paths = write_report(tmp_path / "data", tmp_path / "reports", docs_dir=tmp_path / "docs" / "results")
    page = tmp_path / "docs" / "results" / "index.md"
    assert paths[-2:] == [page, tmp_path / "docs" / "results" / "families.png"]
    assert page.read_text() == (tmp_path / "reports" / "report.md").read_text()
    assert "![families](families.png)" in page.read_text()   # the figure beside the page
    metrics = json.loads((tmp_path / "data" / "titan2" / "mlp" / "eval" / "metrics.json").read_text())
    titan = table_rows(page.read_text(), "## §6.4.3 — Titan II, 3-D path")["mlp"]
    assert float(titan["Cartesian position (in) ours"]) == metrics["path3d.open.pos_err_max"]
    assert float(titan["position / DLS"]) == metrics["path3d.open.pos_err_max_ratio"]
    assert float(titan["open / DLS"]) == metrics["suite.open.pos_err_max_p95_ratio"]


def test_the_docs_page_may_not_overlap_the_report_or_the_data(tmp_path):
    make_data(tmp_path / "data")
    for docs in (tmp_path / "reports", tmp_path / "data" / "results"):
        res = CliRunner().invoke(app, ["report", "--data-root", str(tmp_path / "data"), "--out",
                                       str(tmp_path / "reports"), "--docs", str(docs)])
        assert res.exit_code == 2, res.output
        assert "overlaps" in res.output and "--docs" in res.output
    assert not (tmp_path / "reports").exists()


def write_sim(root, robot, family, errors_max, ratio):
    folder = root / robot / family / "sim"
    (folder / "curves").mkdir(parents=True)
    runs = {family: {"pos_err_max": errors_max, "pos_err_rms": errors_max / 2, "out_of_region_steps": 3,
                     "saturated_substeps": 0, "steps": 3},
            "dls": {"pos_err_max": errors_max / ratio, "pos_err_rms": errors_max / 2 / ratio, "out_of_region_steps": 0,
                    "saturated_substeps": 0, "steps": 3},
            "ratio": {"pos_err_max": ratio, "pos_err_rms": ratio}}
    record = {"format": "ikpipe-sim", "robot": robot, "family": family, "length_unit": "inch",
              "servo": {"control_rate_hz": 1000.0, "servo": "pd", "bandwidth_hz": 20.0}, "paths": {"path3d": runs}}
    (folder / "sim.json").write_text(json.dumps(record))
    clock = {"compute_us_median": 2.0, "compute_us_p99": 5.5, "compute_us_max": 9.0, "deadline_misses": 1}
    (folder / "timing.json").write_text(json.dumps({"path3d": {family: clock, "dls": {**clock, "compute_us_p99": 1.5}}}))
    (folder / "curves" / "path3d.csv").write_text(f"t,error_{family},error_dls\n0.0,0.0,0.0\n0.001,0.1,0.05\n0.002,0.2,0.1\n")


def test_the_physics_loop_section_and_figure_come_from_the_simulations(tmp_path):
    make_data(tmp_path / "data")
    write_sim(tmp_path / "data", "titan2", "mlp", 0.004, 1.38)
    paths = write_report(tmp_path / "data", tmp_path / "reports", docs_dir=tmp_path / "docs")
    page = (tmp_path / "docs" / "index.md").read_text()
    row = table_rows(page, "## Physics loop (MuJoCo)")["titan2"]
    assert row["TCP max"] == "0.004 inch" and row["/ DLS"] == "1.38" and row["C p99 (µs)"] == "5.5"
    assert row["DLS C p99 (µs)"] == "1.5" and row["deadline misses"] == "1" and row["out-of-region steps"] == "3"
    assert (tmp_path / "docs" / "sim.png").read_bytes()[:4] == b"\x89PNG" and tmp_path / "docs" / "sim.png" in paths
    assert "![physics loop](sim.png)" in page


def test_a_report_without_simulations_has_no_physics_loop_section(tmp_path):
    make_data(tmp_path / "data")
    paths = write_report(tmp_path / "data", tmp_path / "reports")
    assert "Physics loop" not in (tmp_path / "reports" / "report.md").read_text()
    assert not (tmp_path / "reports" / "sim.png").exists() and all(p.exists() for p in paths)


def write_stage_log(path, stages):
    """A dvc repro log, a Unix timestamp on every line: ``stages`` is (name, start second) pairs; the
    log ends 7 s after the last start."""
    lines = ["1000 Reproducing experiment 'x'"]
    for name, start in stages:
        lines += [f"{start} Running stage '{name}':", f"{start} > ikpipe {name}", "progress without a stamp"]
    lines.append(f"{stages[-1][1] + 7} Updating lock file 'dvc.lock'")
    path.write_text("\n".join(lines) + "\n")


def test_the_report_gives_each_stage_its_wall_time_from_a_timestamped_log(tmp_path):
    make_data(tmp_path / "data")
    log = tmp_path / "repro.log"
    # a robot name with a hyphen, a family with an underscore, the DLS stages, a study-wide stage
    write_stage_log(log, [("sample@my-arm", 1000), ("train@my-arm-fuzzy_ga", 1004), ("train@my-arm-mlp", 1064),
                          ("eval-dls@my-arm", 1184), ("sample@titan2", 1190), ("export-dls@titan2", 1193),
                          ("report", 1200)])
    text = write_report(tmp_path / "data", tmp_path / "reports", stage_log=log)[0].read_text()
    section = text[text.index("## Stage wall times"):text.index("## Targets")]
    # 4 + 60 + 120 + 6 + 3 + 7 + 7 = 207 s = 3.45 min; train 3.0 min, report 0.1 min
    assert f"From `{log.as_posix()}`: **3.5 min** for 7 stages; sample 0.1, train 3.0, eval 0.1, export 0.1, " \
           "report 0.1 min." in section
    rows = table_rows(section, "## Stage wall times")
    assert rows["sample"] == {"stage (s)": "sample", "my-arm": "4", "titan2": "3"}
    assert rows["train"] == {"stage (s)": "train", "my-arm": "fuzzy_ga 60, mlp 120", "titan2": ""}
    assert rows["eval"]["my-arm"] == "dls 6" and rows["export"]["titan2"] == "dls 7"
    assert rows["report"] == {"stage (s)": "report", "my-arm": "7", "titan2": ""}
    assert "## Stage wall times" not in write_report(tmp_path / "data", tmp_path / "r2")[0].read_text()


def test_the_thesis_setup_run_shows_its_stage_times_when_its_log_is_there(tmp_path):
    make_data(tmp_path / "data")
    setup = tmp_path / "runs" / "thesis"
    write_eval(setup, "planar3r", "mlp", errors("circle", 0.0031, 2.5e-5, 5.1e-5, 0.0119, 0.0009, 1.02))
    write_stage_log(setup / "repro.log", [("sample@planar3r", 2000), ("train@planar3r-mlp", 2005)])
    text = write_report(tmp_path / "data", tmp_path / "reports", thesis_setup_root=setup)[0].read_text()
    section = text[text.index("### Its stage wall times"):text.index("## Model size")]
    assert f"`{setup.as_posix()}/repro.log`: **0.2 min** for 2 stages" in section
    assert table_rows(section, "### Its stage wall times")["train"]["planar3r"] == "mlp 7"


def test_a_stage_log_that_is_missing_or_has_no_stage_exits_2(tmp_path):
    make_data(tmp_path / "data")
    (tmp_path / "plain.log").write_text("Running stage 'sample@titan2':\n1000 no stage here\n")
    for log in (tmp_path / "nowhere.log", tmp_path / "plain.log"):
        res = CliRunner().invoke(app, ["report", "--data-root", str(tmp_path / "data"), "--out", str(tmp_path / "r"),
                                       "--stage-log", str(log)])
        assert res.exit_code == 2 and str(log) in res.output and "timestamp" in res.output, res.output
        assert not (tmp_path / "r").exists()
