"""The report's physics-loop section: every ``ikpipe sim`` under the data root (OUT/sim.json, timing.json
and curves/ of data/<robot>/<family>/sim), as a table beside the kinematic results and a figure of the TCP
error over time (:mod:`ikpipe.sim`; docs/simulation.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import IkpipeError
from ..evaluation import plots
from ..fileio import load_json_bounded

FIGURE = "sim.png"


def collect(data_root: Path) -> list[dict]:
    """Every simulation under ``data_root``: robot, family, its sim.json record, timing and folder, sorted."""
    found = []
    for path in sorted(Path(data_root).glob("*/*/sim/sim.json")):
        advice = f"rerun ikpipe sim for {path.parts[-4]} {path.parts[-3]}"
        record = load_json_bounded(path, "simulation", advice)
        timing = load_json_bounded(path.with_name("timing.json"), "simulation timing", advice)
        if not isinstance(record, dict) or record.get("format") != "ikpipe-sim" or not isinstance(timing, dict):
            raise IkpipeError(f"{path} or its timing.json is not what ikpipe sim writes; {advice}")
        found.append({"robot": path.parts[-4], "family": record["family"], "record": record, "timing": timing,
                      "folder": path.parent})
    return found


def _g(value: float) -> str:
    return f"{value:.3g}"


def _schedulers(sims: list[dict]) -> str:
    """The schedulers the simulations' loops ran under (timing.json), e.g. "SCHED_FIFO"."""
    found = {who.get("scheduler", "not recorded") for sim in sims for runs in sim["timing"].values()
             for name, who in runs.items() if name != "ratio"}
    return ", ".join(sorted(found))


def section(sims: list[dict]) -> list[str]:
    """The Markdown lines of the physics-loop section (none without simulations)."""
    if not sims:
        return []
    servo = sims[0]["record"]["servo"]
    lines = [
        "## Physics loop (MuJoCo)", "",
        f"The exported C module called once per control period ({servo['control_rate_hz']:g} Hz) in a MuJoCo "
        f"simulation of the arm: {servo['servo']} servos of {servo['bandwidth_hz']:g} Hz bandwidth with gravity "
        "compensation, the URDF's inertias or the default link of a robot file (docs/simulation.md). The exact "
        "DLS's C runs the same loop; `/ DLS` is the model's TCP error over the DLS's. Call times are the "
        "module's wall time per call through ctypes on this machine; a deadline miss is a call longer than "
        f"the control period. Scheduler of the control loops: {_schedulers(sims)}.", "",
        "| Robot | Family | Path | TCP max | / DLS | TCP RMS | / DLS | C p99 (µs) | DLS C p99 (µs) | deadline misses "
        "| out-of-region steps | saturated substeps |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for sim in sims:
        family, unit = sim["family"], sim["record"]["length_unit"]
        for name, runs in sim["record"]["paths"].items():
            mine, ratio, timing = runs[family], runs["ratio"], sim["timing"][name]
            lines.append(
                f"| {sim['robot']} | {family} | {name} | {_g(mine['pos_err_max'])} {unit} | {_g(ratio['pos_err_max'])} "
                f"| {_g(mine['pos_err_rms'])} {unit} | {_g(ratio['pos_err_rms'])} "
                f"| {_g(timing[family]['compute_us_p99'])} | {_g(timing['dls']['compute_us_p99'])} "
                f"| {timing[family]['deadline_misses']} | {mine['out_of_region_steps']} | {mine['saturated_substeps']} |")
    return [*lines, "", f"![physics loop]({FIGURE})", ""]


def write_figure(sims: list[dict], path: Path) -> Path | None:
    """One panel per robot and path, every simulated family and the DLS; None without simulations."""
    panels: dict[tuple[str, str], dict] = {}
    for sim in sims:
        for name in sim["record"]["paths"]:
            table = np.loadtxt(sim["folder"] / "curves" / f"{name}.csv", delimiter=",", skiprows=1, ndmin=2)
            panel = panels.setdefault((sim["robot"], name), {
                "label": f"{sim['robot']} {name}", "unit": sim["record"]["length_unit"], "t": table[:, 0],
                "curves": {"dls": table[:, 2]}})
            panel["curves"][sim["family"]] = table[:, 1]
    if not panels:
        return None
    return plots.physics_loop_errors([panels[key] for key in sorted(panels)], path)
