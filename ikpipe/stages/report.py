"""Collect every ``<data-root>/<robot>/<family>/eval/metrics.json`` into ``reports/``: Markdown tables laid
out like thesis Table 6-3 (planar3r circle; and §6.4.3's Titan II figures) and Table 6-4 (timing), the
thesis' values in a column beside ours, what moves the arm (the J† columns of the linear task rows), the
generalisation suite, the steps outside the working region, the acceptance targets, and one figure
comparing the families; with ``--mlflow`` the files are also logged to MLflow.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path
from typing import NamedTuple

from .. import REFERENCE, mlflow_runs
from ..errors import IkpipeError
from ..evaluation import plots
from ..fileio import check_npz_members, load_json_bounded, staged_outputs, write_json_atomic, write_text_atomic
from ..kinematics import NAME_PATTERN
from . import report_sim, report_times
from .report_thesis import (COLUMN_NAMES, COLUMNS, FAMILIES, TABLE_6_4_COLUMNS, THESIS_ROBOTS, THESIS_TABLE_6_3,
                            THESIS_TABLE_6_4, THESIS_TITAN)
from .inputs import check_output_apart

TARGETS = (
    ("titan2", "mlp", "path3d.open.pos_err_max_ratio", 1.1, "3-D path open-loop position error / DLS's own", ""),
    ("titan2", "mlp", "path3d.closed.pos_err_max_ratio", 1.1, "3-D path closed-loop position error / DLS's own",
     ""),
    ("titan2", "mlp", "suite.open.pos_err_max_p95_ratio", 1.1, "suite open-loop p95 position error / DLS's", ""),
    ("titan2", "mlp", "suite.closed.pos_err_max_p95_ratio", 1.1, "suite closed-loop p95 position error / DLS's",
     ""),
) + tuple(
    ("titan2", family, "path3d.open.pos_err_max_ratio", 5.0, "3-D path open-loop position error / DLS's own", "")
    for family in FAMILIES
) + tuple(
    ("planar3r", "mlp", f"{traj}.open.pos_err_max_ratio", 1.1, f"{traj} open-loop position error / DLS's own", "")
    for traj in ("circle", "rectangle")
) + tuple(
    ("planar3r", family, f"{traj}.closed.pos_err_max", 0.001, f"{traj} closed-loop position error", "m")
    for family in FAMILIES for traj in ("circle", "rectangle")
) + tuple(
    ("planar3r", family, f"circle.open.{column}", thesis / 10, f"circle {name}, 1/10 of the thesis' {thesis:g}", unit)
    for family in ("rbf", "grnn", "anfis", "fuzzy_ga")
    for column, thesis, (name, unit) in zip(COLUMNS, THESIS_TABLE_6_3[family], COLUMN_NAMES)
) + tuple(
    ("wam7", "mlp", f"{traj}.closed.pos_err_max", 0.001, f"{traj} closed-loop position error", "m")
    for traj in ("circle", "path3d", "teleop")
) + tuple(
    (robot, family, f"{traj}.open.pos_err_max_ratio", 1.1, f"{traj} open-loop position error / DLS's own", "")
    for robot, trajs in (("titan2", ("teleop",)), ("wam7", ("circle", "path3d", "teleop")))
    for family in ("mlp", "rbf") for traj in trajs
) + tuple(
    (robot, family, f"suite.{mode}.pos_err_max_p95_ratio", 1.1 if robot == "wam7" and family in ("mlp", "rbf") else 3.0,
     f"suite {mode}-loop p95 position error / DLS's", "")
    for robot in ("titan2", "wam7") for family in FAMILIES for mode in ("open", "closed")
) + tuple(
    (robot, REFERENCE, f"{traj}.open.outside_steps", 0, f"{traj} steps of the exact DLS outside the region", "steps")
    for robot, trajs in (("titan2", ("path3d", "circle", "rectangle", "teleop")), ("wam7", ("path3d", "circle", "teleop")))
    for traj in trajs
)
"""The project's acceptance targets: the MLP as good as the DLS it imitates (position error within 10 %
of the DLS's own on the Titan II 3-D path, open and closed loop, on the suite's p95, and on the planar
circle and rectangle), every Titan II family within 5× the DLS on the 3-D path, every planar family
within 1 mm in closed loop, every Table 6-3 maximum of the other families ≤ 1/10 of the thesis'; for
the teleoperated pair, the task's region holding every named path (the exact DLS never leaves it), the
MLP and the RBF within 10 % of the DLS on the teleop path (and on every WAM path and the WAM's suite),
and every family's suite p95 within 3× the DLS; on the redundant WAM (beyond the thesis) the MLP within
1 mm in closed loop on each of its paths: robot, family, metric, upper bound, meaning, unit."""

TALLIES = (("titan2", "path3d.open.pos_err_max_ratio", 1.5, "3-D path open-loop position error / DLS's own"),)
"""Shown below the targets: how many families of a robot have a metric within a bound (robot, metric,
bound, meaning)."""


def collect(data_root: Path) -> list[dict]:
    """Every evaluation under ``data_root``: dicts with robot, family (the folder: a family's, or the
    exact DLS reference's, marked ``reference``), metrics (metrics.json and timing.json beside it) and
    eval info (eval.json), sorted by robot, the reference first, then by family."""
    found = []
    for path in sorted(Path(data_root).glob("*/*/eval/metrics.json")):
        robot, family = path.parts[-4], path.parts[-3]
        advice = f"rerun ikpipe eval for {robot} {family}"
        metrics = load_json_bounded(path, "evaluation", advice)
        timing = path.with_name("timing.json")
        if timing.exists():
            timing_doc = load_json_bounded(timing, "evaluation timing", advice)
            if not isinstance(metrics, dict) or not isinstance(timing_doc, dict):
                raise IkpipeError(f"{path} or its timing.json is not a JSON object of metrics; {advice}")
            metrics.update(timing_doc)
        info_path = path.with_name("eval.json")
        info = load_json_bounded(info_path, "evaluation settings", advice) if info_path.exists() else {}
        _check_metrics(path, metrics, info, advice)
        found.append({"robot": robot, "family": family, "metrics": metrics, "info": info,
                      "reference": family == REFERENCE,   # data/<robot>/dls: the reference's folder
                      "model_dir": path.parent.parent / "model"})
    if not found:
        raise IkpipeError(f"no evaluations found: {data_root}/<robot>/<family>/eval/metrics.json does not exist; "
                          "run `ikpipe eval` first (or give --data-root)")
    return sorted(found, key=lambda e: (e["robot"], not e["reference"], e["family"]))


def _check_metrics(path: Path, metrics, info, advice: str) -> None:
    """IkpipeError unless ``metrics`` maps names to finite numbers (or null) and ``info`` is a mapping:
    what ``ikpipe eval`` writes."""
    if not isinstance(metrics, dict) or not isinstance(info, dict):
        raise IkpipeError(f"{path} (or its timing.json / eval.json) is not a JSON object of metrics; {advice}")
    for key, value in metrics.items():
        number = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        if not (number or value is None):
            raise IkpipeError(f"{path}: metric {key!r} is {value!r}, not a finite number; {advice}")


def _fmt(value) -> str:
    if value is None:
        return "—"
    if float(value).is_integer() and abs(value) >= 1000:
        return str(int(value))      # step counts in full, not 1.12e+03
    return f"{value:.3g}"


def _error_table(entries: list[dict], robot: str, traj: str, thesis: dict, units: tuple[str, ...]) -> list[str]:
    rows = [e for e in entries if e["robot"] == robot and f"{traj}.open.pos_err_max" in e["metrics"]]
    if not rows:
        return [f"_No evaluation of {robot} {traj} found._", ""]
    head = ["Family"]
    for name, unit in zip(("J† (all columns)", "joint velocity", "Cartesian velocity", "Cartesian position"), units):
        label = f"{name} ({unit})" if unit else name
        head += [f"{label} ours", "thesis"]
    head += ["position / DLS", "closed-loop position", "clamps", "J† linear columns ours",
             f"suite p95 open ({units[3]})", "open / DLS", f"suite p95 closed ({units[3]})", "closed / DLS",
             "out-of-region steps open/closed", "suite out-of-region steps open/closed"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for e in rows:
        m = e["metrics"]
        ref = thesis.get(e["family"], (None,) * 4)
        cells = [e["family"]]
        for col, value in zip(COLUMNS, ref):
            cells += [_fmt(m.get(f"{traj}.open.{col}")), _fmt(value)]
        cells += [_fmt(m.get(f"{traj}.open.pos_err_max_ratio")), _fmt(m.get(f"{traj}.closed.pos_err_max")),
                  _fmt(m.get(f"{traj}.open.clamps")), _fmt(m.get(f"{traj}.open.pinv_lin_err_max"))]
        for mode in ("open", "closed"):
            cells += [_fmt(m.get(f"suite.{mode}.pos_err_max_p95")), _fmt(m.get(f"suite.{mode}.pos_err_max_p95_ratio"))]
        cells += [_pair(m, f"{traj}.{{}}.outside_steps"), _pair(m, "suite.{}.outside_steps")]
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


def _pair(metrics: dict, pattern: str) -> str:
    """``open/closed`` values of the metric ``pattern.format(mode)``."""
    return "/".join(_fmt(metrics.get(pattern.format(mode))) for mode in ("open", "closed"))


def _timing_table(entries: list[dict], robot: str) -> list[str]:
    rows = [e for e in entries if e["robot"] == robot]
    trajs = [t for t in TABLE_6_4_COLUMNS if any(f"{t}.time.model_us" in e["metrics"] for e in rows)]
    if not trajs:
        return [f"_No timing of {robot} found._", ""]
    head = ["Method"] + [f"{t} ours (ms total / µs per step)" for t in trajs] + ["thesis (ms)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def cell(m, t, method):
        per = m.get(f"{t}.time.{method}_us")
        total = m.get(f"{t}.time.{method}_total_ms")
        return "—" if per is None else f"{total:.4g} / {per:.3g}"

    thesis_cols = [TABLE_6_4_COLUMNS[t] for t in trajs]
    timed = [e for e in rows if any(f"{t}.time.svd_us" in e["metrics"] for t in trajs)]
    base = next((e for e in timed if e["reference"]), (timed or rows)[0])["metrics"]
    for method, label, key in (("svd", "conventional (SVD DLS)", "conventional"), ("chol", "Cholesky DLS", None)):
        thesis = "—" if key is None else " / ".join(f"{THESIS_TABLE_6_4[key][c]:g}" for c in thesis_cols)
        lines.append("| " + " | ".join([label] + [cell(base, t, method) for t in trajs] + [thesis]) + " |")
    for e in rows:
        if e["reference"]:
            continue
        thesis = " / ".join(f"{THESIS_TABLE_6_4['ann'][c]:g}" for c in thesis_cols) if e["family"] == "mlp" else "—"
        lines.append("| " + " | ".join([e["family"]] + [cell(e["metrics"], t, "model") for t in trajs]
                                       + [thesis]) + " |")
    speedups = []
    for e in rows:
        if not e["reference"]:
            vals = [e["metrics"].get(f"{t}.time.svd_over_model") for t in trajs]
            speedups.append(f"{e['family']}: " + ", ".join(f"{t} {_fmt(v)}×" for t, v in zip(trajs, vals)))
    lines.append("")
    if speedups:
        lines += ["Speed-up of each model over the SVD DLS in the same process (thesis: ≈4×): "
                  + "; ".join(speedups) + ".", ""]
    return lines


class SetupRun(NamedTuple):
    """A run of ``params/thesis.yaml`` (``--thesis-setup``): its data root, the evaluations collected
    there, and its ``repro.log`` when it has one."""

    root: str
    entries: list[dict]
    stages: report_times.StageLog | None


def _setup_comparison(entries: list[dict], run: SetupRun) -> list[str]:
    """Three columns per family and metric: the thesis' value, ikpipe run at the thesis' setup (``run``)
    and ikpipe's design (``entries``), for Table 6-3 (planar circle), §6.4.3 (Titan II 3-D path) and
    Table 6-4 (speed-up over the SVD DLS); then the run's stage times, when its log is there."""
    def metrics(where: list[dict], robot: str, family: str) -> dict:
        return next((e["metrics"] for e in where if e["robot"] == robot and e["family"] == family), {})

    lines = ["## The thesis' setup beside ikpipe's design", "",
             f"`thesis`: the thesis' value; `at its setup`: ikpipe run with the thesis' sizes and sampling "
             f"(`params/thesis.yaml`; every value from `{run.root}/<robot>/<family>/eval/metrics.json`, "
             f"the run's params.yaml and dvc.lock beside them); `ikpipe`: this report's own runs.", ""]
    for title, robot, traj, thesis, units in (
            ("Table 6-3, planar circle", "planar3r", "circle", THESIS_TABLE_6_3, ("", "rad/s", "m/s", "m")),
            ("§6.4.3, Titan II 3-D path", "titan2", "path3d", THESIS_TITAN, ("", "rad/s", "in/s", "in"))):
        head = ["Family"]
        for name, unit in zip(("J†", "joint velocity", "Cartesian velocity", "position"), units):
            label = f"{name} ({unit})" if unit else name
            head += [f"{label} thesis", "at its setup", "ikpipe"]
        head += ["position / DLS at its setup", "ikpipe"]
        lines += [f"### {title} (open loop, maxima)", "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for family in FAMILIES:
            ours, theirs = metrics(entries, robot, family), metrics(run.entries, robot, family)
            cells = [family]
            for column, value in zip(COLUMNS, thesis.get(family, (None,) * 4)):
                key = f"{traj}.open.{column}"
                cells += [_fmt(value), _fmt(theirs.get(key)), _fmt(ours.get(key))]
            key = f"{traj}.open.pos_err_max_ratio"
            cells += [_fmt(theirs.get(key)), _fmt(ours.get(key))]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["### Table 6-4, speed-up over the SVD DLS in the same process", "",
              "The thesis' ratio is its conventional time over its ANN's (Table 6-4); ours are "
              "`time.svd_over_model` of each run.", ""]
    for robot, title in (("titan2", "Titan II"), ("planar3r", "3-DOF planar arm")):
        trajs = [t for t in TABLE_6_4_COLUMNS if any(f"{t}.time.svd_over_model" in e["metrics"]
                                                      for e in entries + run.entries if e["robot"] == robot)]
        if not trajs:
            continue
        head = ["Family"] + [f"{t} {column}" for t in trajs for column in ("thesis", "at its setup", "ikpipe")]
        lines += [f"**{title}**", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for family in FAMILIES:
            ours, theirs = metrics(entries, robot, family), metrics(run.entries, robot, family)
            cells = [family]
            for t in trajs:
                c = TABLE_6_4_COLUMNS[t]
                thesis = THESIS_TABLE_6_4["conventional"][c] / THESIS_TABLE_6_4["ann"][c] if family == "mlp" else None
                key = f"{t}.time.svd_over_model"
                cells += [_fmt(thesis), _fmt(theirs.get(key)), _fmt(ours.get(key))]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    if run.stages:
        lines += ["### Its stage wall times", "", *report_times.stage_table(run.stages)]
    return lines


def _other_robots(entries: list[dict]) -> list[str]:
    """A section per evaluated robot outside the thesis' tables (the redundant WAM, a user's URDF arm):
    every family × trajectory with its open-loop drift beside the DLS's, the closed-loop error and the
    suite's p95 ratios."""
    lines = []
    for robot in sorted({e["robot"] for e in entries} - set(THESIS_ROBOTS)):
        rows = [e for e in entries if e["robot"] == robot]
        unit = next((e["info"].get("length_unit") for e in rows if e["info"].get("length_unit")), "")
        head = ["Family", "Trajectory", f"open: max position ({unit})", "open / DLS", f"closed: max position ({unit})",
                "closed / DLS", "max orientation (rad, open)", "clamps (open/closed)", "out-of-region steps open/closed"]
        lines += [f"## {robot} (beyond the thesis' tables)", "",
                  "Minimum-norm DLS labels and reference (a redundant arm's self-motion is left to J†); the "
                  "suite rows are the 95th percentiles over its random paths.", "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for e in rows:
            for label, c in _path_rows(e["metrics"]):
                lines.append("| " + " | ".join([e["family"], label, c["open"], c["open_ratio"], c["closed"],
                                                c["closed_ratio"], c["orientation"], c["clamps"], c["outside"]]) + " |")
        lines.append("")
    return lines


def _trajectories(metrics: dict) -> list[str]:
    """The named trajectories an evaluation's metrics hold, sorted."""
    return sorted({k.split(".")[0] for k in metrics if k.endswith(".open.pos_err_max")})


def _path_rows(metrics: dict) -> list[tuple[str, dict[str, str]]]:
    """(row label, formatted cells) per named trajectory of ``metrics`` and, when evaluated, for the
    suite (its p95 figures): cells open, open_ratio, closed, closed_ratio (largest position errors and
    their ratios to the DLS's), orientation (open loop; none for the suite), clamps and outside
    (open/closed pairs)."""
    def cells(prefix: str, stat: str, orientation: str) -> dict[str, str]:
        return {"open": _fmt(metrics.get(f"{prefix}.open.pos_err_max{stat}")),
                "open_ratio": _fmt(metrics.get(f"{prefix}.open.pos_err_max{stat}_ratio")),
                "closed": _fmt(metrics.get(f"{prefix}.closed.pos_err_max{stat}")),
                "closed_ratio": _fmt(metrics.get(f"{prefix}.closed.pos_err_max{stat}_ratio")),
                "orientation": orientation, "clamps": _pair(metrics, f"{prefix}.{{}}.clamps"),
                "outside": _pair(metrics, f"{prefix}.{{}}.outside_steps")}

    rows = [(traj, cells(traj, "", _fmt(metrics.get(f"{traj}.open.ori_err_max")))) for traj in _trajectories(metrics)]
    if "suite.open.pos_err_max_p95" in metrics:
        rows.append((f"suite ({_fmt(metrics.get('suite.paths'))} paths, p95)", cells("suite", "_p95", "—")))
    return rows


def _summary_table(entries: list[dict]) -> list[str]:
    head = ["Robot", "Trajectory", "Family", "open: max position", "open / DLS", "closed: max position",
            "max orientation (rad, open)", "clamps (open/closed)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for e in entries:
        for label, c in _path_rows(e["metrics"]):
            lines.append("| " + " | ".join([e["robot"], label, e["family"], c["open"], c["open_ratio"], c["closed"],
                                            c["orientation"], c["clamps"]]) + " |")
    return lines + [""]


def _targets_table(entries: list[dict]) -> list[str]:
    lines = ["| Robot | Family | Target | Bound | Ours | Verdict |", "|---|---|---|---|---|---|"]
    for robot, family, key, bound, what, unit in TARGETS:
        entry = next((e for e in entries if e["robot"] == robot and e["family"] == family), None)
        value = None if entry is None else entry["metrics"].get(key)
        if value is None:
            verdict = "not evaluated"
        elif value <= bound:
            verdict = "met"
        else:
            verdict = f"missed by {value - bound:.3g}{' ' + unit if unit else ''}" + (
                f" ({value / bound:.2f}× the bound)" if bound else "")
        suffix = f" {unit}" if unit else ""
        lines.append(f"| {robot} | {family} | {what} (`{key}`) | ≤ {bound:g}{suffix} | {_fmt(value)} | {verdict} |")
    lines.append("")
    for robot, key, bound, what in TALLIES:
        values = {e["family"]: e["metrics"].get(key) for e in entries
                  if e["robot"] == robot and e["family"] in FAMILIES}
        within = [f for f, v in values.items() if v is not None and v <= bound]
        evaluated = sum(v is not None for v in values.values())
        lines += [f"{robot} families with {what} (`{key}`) ≤ {bound:g}: {len(within)} of {evaluated} evaluated"
                  + (f" ({', '.join(within)})" if within else "") + ".", ""]
    return lines


def model_size(model_dir: Path) -> dict:
    """Size of a trained model folder: stored numbers (all arrays), neurons and fuzzy systems
    as recorded in the ``train_metrics.json`` beside it (None where a family has none)."""
    import numpy as np

    size = {"values": None, "neurons": None, "systems": None}
    arrays = Path(model_dir) / "arrays.npz"
    if arrays.exists():
        check_npz_members(arrays, "model arrays", "retrain with ikpipe train")
        with np.load(arrays, allow_pickle=False) as npz:
            size["values"] = int(sum(npz[k].size for k in npz.files))
    metrics_path = Path(model_dir).parent / "train_metrics.json"
    if metrics_path.exists():
        doc = load_json_bounded(metrics_path, "train metrics", "retrain with ikpipe train")
        groups = (doc.get("groups") if isinstance(doc, dict) else None) or []
        if any("neurons" in g for g in groups):
            size["neurons"] = int(sum(g.get("neurons", 0) for g in groups))
        if any("systems" in g for g in groups):
            size["systems"] = int(sum(len(g["systems"]) for g in groups))
    return size


def _size_table(entries: list[dict]) -> list[str]:
    """Model size and per-call time per robot × family (the thesis' case against RBF/GRNN, §6.4.1)."""
    lines = ["| Robot | Family | stored numbers | neurons | fuzzy systems | per-call time (µs, first trajectory) |",
             "|---|---|---|---|---|---|"]
    for e in entries:
        if e["reference"] or "model_dir" not in e:
            continue
        size = model_size(e["model_dir"])
        first = next((k for k in sorted(e["metrics"]) if k.endswith(".time.model_us")), None)
        per_call = e["metrics"][first] if first else None
        lines.append(f"| {e['robot']} | {e['family']} | {size['values'] or '—'} | {size['neurons'] or '—'} | "
                     f"{size['systems'] or '—'} | {_fmt(per_call)} |")
    return [*lines, ""]


def build_report(entries: list[dict], thesis_setup: SetupRun | None = None, sims: list[dict] = (),
                 stages: report_times.StageLog | None = None) -> str:
    """The Markdown report for collected evaluations; with ``thesis_setup``, the comparison with the
    thesis' setup; with ``sims`` (:mod:`.report_sim`), the physics loop; with ``stages``, the study's
    stage wall times."""
    lines = [
        "# ikpipe evaluation report", "",
        "All errors are maxima of |error| over every element and step along the path each predictor drives "
        "itself (open loop: θ_{k+1} = θ_k + J†(θ_k)·ẋ_d·Δt, as the thesis; closed loop: CLIK). "
        "`dls` is the exact DLS reference the models imitate; `position / DLS` is the model's open-loop "
        "position error over the DLS reference's own.", "",
        "The `J† (all columns)` column is the one compared with the thesis: its figures (Figures 6-3, 6-11, "
        "6-20) are over every element of J†. The paths command position and hold the orientation (ω_d = 0), "
        "so in open loop only the J† columns of the linear task rows move the arm: `J† linear columns` is the "
        "error over those "
        "(columns 1–3 of the Titan II's 6 × 6 J†; on the planar arm both columns are linear, so it equals "
        "the all-columns figure).", "",
        "The suite (`suite p95`) is the 95th percentile over random smooth closed paths in the working region "
        "of each path's maximum position error (open and closed loop), and its ratio to the exact DLS's "
        "along its own paths; the paths are those the DLS follows without a clamp and inside the region, the "
        "same for every family. Out-of-region steps count tracked configurations the model's region guard "
        "rejects (the DLS: the dataset's region).", "",
        "## Table 6-3 — 3-DOF planar arm, circle (open loop)", "",
        *_error_table(entries, "planar3r", "circle", THESIS_TABLE_6_3, ("", "rad/s", "m/s", "m")),
        "## §6.4.3 — Titan II, 3-D path (open loop)", "",
        *_error_table(entries, "titan2", "path3d", THESIS_TITAN, ("", "rad/s", "in/s", "in")),
        "## Table 6-4 — inverse-kinematics time", "",
        "One configuration per call as in the 200 Hz loop, same process and trajectory for all methods, "
        "median of repeats; totals are per-step time × trajectory steps. The thesis' columns are Original "
        "(the Titan's 3-D path, our path3d), Circle and Rectangular; it timed compiled code on 2007 hardware, "
        "so compare ratios, not milliseconds.", "",
        "### Titan II", "", *_timing_table(entries, "titan2"),
        "### 3-DOF planar arm", "", *_timing_table(entries, "planar3r"),
        *(_setup_comparison(entries, thesis_setup) if thesis_setup else []),
        *_other_robots(entries),
        "## Model size and per-call time", "",
        "The thesis rejected RBF and GRNN for their neuron counts (one per training sample) and memory.", "",
        *_size_table(entries),
        *report_sim.section(list(sims)),
        *(["## Stage wall times", "", *report_times.stage_table(stages)] if stages else []),
        "## Targets", "", *_targets_table(entries),
        "## Every trajectory", "",
        *_summary_table(entries),
        "![families](families.png)", "",
    ]
    return "\n".join(lines)


PAGE_MARKS = {"index.md": "report", "families.png": "figure", report_sim.FIGURE: "figure"}
"""The docs site's results page (``--docs``): the report and its figure, what replaces them there."""


def write_report(data_root: Path, out_dir: Path, mlflow: bool = False, thesis_setup_root: Path | None = None,
                 docs_dir: Path | None = None, stage_log: Path | None = None) -> list[Path]:
    """Write ``report.md``, ``summary.json`` (every collected metric), ``families.png`` (and ``sim.png``) into ``out_dir``;
    with ``thesis_setup_root`` (the evaluations of a run of ``params/thesis.yaml``, laid out as the data
    root, with its ``repro.log`` when there is one) the report compares the thesis, that run and ours; with
    ``stage_log`` (a timestamped ``dvc repro`` log, :mod:`.report_times`), it gives the study's stage wall
    times; with ``docs_dir``, the same report and
    figure are also the docs site's results page (``index.md``, ``families.png``); with ``mlflow``, also
    log the files to a report run in each reported robot's MLflow experiment
    (:func:`ikpipe.mlflow_runs.log_report`)."""
    if mlflow:
        mlflow_runs.check_store(create=True)
    entries = collect(data_root)
    if mlflow:
        _check_experiment_names(data_root, sorted({e["robot"] for e in entries}))
    setup = None
    if thesis_setup_root is not None:
        if not Path(thesis_setup_root).is_dir():
            raise IkpipeError(f"--thesis-setup {thesis_setup_root} is not a folder; give the data root of a run of "
                              "params/thesis.yaml (docs/discussion.md: the thesis at its own setup), or leave the option out")
        setup_log = Path(thesis_setup_root) / "repro.log"
        setup = SetupRun(Path(thesis_setup_root).as_posix(), collect(thesis_setup_root),
                         report_times.read_stage_log(setup_log) if setup_log.exists() else None)
    stages = None if stage_log is None else report_times.read_stage_log(stage_log)
    out_dir = Path(out_dir)
    if docs_dir is not None:
        check_output_apart(docs_dir, {"--out folder": out_dir, "--data-root folder": data_root}, "--docs")
    sims = report_sim.collect(data_root)
    marks = {"report.md": "report", "summary.json": "report summary", "families.png": "figure", report_sim.FIGURE: "figure"}
    with staged_outputs(out_dir, marks=marks) as staging:   # all the files or none
        written = _write_report_files(entries, staging, setup, sims, stages)
    paths = [out_dir / name for name in written]
    if docs_dir is not None:
        pages = {"index.md": "report.md", **{name: name for name in written if name.endswith(".png")}}
        with staged_outputs(docs_dir, marks=PAGE_MARKS) as page:
            for name, source in pages.items():
                shutil.copyfile(out_dir / source, page / name)
        paths += [Path(docs_dir) / name for name in pages]
    if mlflow:
        mlflow_runs.log_report(sorted({e["robot"] for e in entries}), paths)
    return paths


def _check_experiment_names(data_root: Path, robots: list[str]) -> None:
    """IkpipeError unless every robot folder of ``data_root`` is named as a robot may be: the folder's name
    becomes an MLflow experiment's name and its artifact location, so no path and no odd characters."""
    for robot in robots:
        if not NAME_PATTERN.fullmatch(robot):
            raise IkpipeError(f"--mlflow: folder {Path(data_root) / robot} would name an MLflow experiment, but "
                              f"{robot!r} is not a robot name (letters, digits, _ and -, starting with a letter, at "
                              "most 64 characters); rename the folder after its robot, or leave out --mlflow")


def _write_report_files(entries: list[dict], out_dir: Path, thesis_setup: SetupRun | None = None,
                        sims: list[dict] = (), stages: report_times.StageLog | None = None) -> list[str]:
    """Write the report's files into ``out_dir``; returns their names (``sim.png`` only with simulations)."""
    write_text_atomic(out_dir / "report.md", build_report(entries, thesis_setup, sims, stages))
    figure = report_sim.write_figure(list(sims), out_dir / report_sim.FIGURE)
    write_json_atomic(out_dir / "summary.json", {f"{e['robot']}/{e['family']}": e["metrics"] for e in entries})
    rows = []
    for e in entries:
        m = e["metrics"]
        unit = e["info"].get("length_unit", "")
        for traj in _trajectories(m):
            rows.append({"label": f"{e['robot']} {traj}", "family": e["family"], "unit": unit,
                         "open": m.get(f"{traj}.open.pos_err_max"), "closed": m.get(f"{traj}.closed.pos_err_max")})
    plots.family_comparison(rows, out_dir / "families.png")
    return ["report.md", "summary.json", "families.png", *([report_sim.FIGURE] if figure is not None else [])]
