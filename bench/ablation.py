"""Ablation of the default preset on titan2: what the region, the conditioning rule, dropping q6 and λ buy.

For the families mlp and rbf, each row samples a dataset (15,000 configurations, seed 0, uniform,
split 0.7/0.15/0.15), trains on it with the given params.yaml and evaluates the model on the
trajectories of its ``eval`` section (``--no-plots --no-mlflow``), all through the ``ikpipe``
command line:

1. default: the params.yaml working region (``sample.titan2.region``), λ = 0.01, invariant inputs dropped;
2. full joint box (no region: the thesis' sampling), λ = 0.01;
3. full joint box with the conditioning rule only (``--region '{min_sigma: 0.1}'``), λ = 0.01;
4. default region with the invariant joint q6 kept as an input (``--set drop_invariant_inputs=false``);
5. default region with λ = 0.1.

Rows 1 and 4 share one dataset; every dataset is sampled once. The mlp is trained with
``--set epochs=60`` on every row to keep the bench affordable (the default preset trains longer);
the rbf uses the params as they are. The exact DLS is evaluated once per λ (its figures depend on
the dataset only through λ). Columns: train wall time (``train_metrics.json`` ``wall_time_s``),
test max-abs J† error, and on the trajectory ``path3d``: open- and closed-loop max position error
÷ the exact DLS's at the same λ, the open-loop max position error, the J† error along the open-loop
path (its linear columns, ``pinv_lin_err_max``, where the metrics have it, else every element), and
the generalisation suite's p95 ratios where the metrics have them ("—" otherwise).

Prints a Markdown table with the commands of every row below it; ``--out`` writes the figures as
JSON. Outputs go to ``--work``; a step whose outputs exist there (made by the same command) is
skipped, so a rerun resumes. The code that runs is whichever ``ikpipe`` package the environment
gives this interpreter (``python -P -m ikpipe``: ``PYTHONPATH`` decides, the current folder does not
shadow it); the output names it. About an hour on a 2-core machine (mostly the mlp's LM training and
the Titan trajectories tracked one step per call).

    python bench/ablation.py [--work /tmp/ikpipe-ablation] [--families mlp,rbf] [--rows 1,2,3,4,5]
                             [--params params.yaml] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

ROBOT = "titan2"
FAMILIES = ("mlp", "rbf")
TRAJECTORY = "path3d"
FAMILY_SETS = {"mlp": ("epochs=60",), "rbf": ()}
"""--set overrides per family on every row (the mlp's shortened training)."""

IKPIPE = [sys.executable, "-P", "-m", "ikpipe"]
"""The command line; -P (Python >= 3.11) keeps the working folder's ikpipe/ from shadowing PYTHONPATH."""

SAMPLE_ARGS = ("--n", "15000", "--seed", "0", "--sampler", "uniform", "--split", "0.7,0.15,0.15")


@dataclass(frozen=True)
class Dataset:
    """One sampled dataset: λ and the working region (``"params"``: the params.yaml one, None: the box)."""

    name: str
    damping: float
    region: str | None


@dataclass(frozen=True)
class Row:
    label: str
    what: str
    dataset: Dataset
    sets: tuple[str, ...] = ()


REGION_001 = Dataset("region-l0.01", 0.01, "params")
ROWS = {
    1: Row("default", "params.yaml region, λ = 0.01, invariant inputs dropped", REGION_001),
    2: Row("full box", "whole joint box (thesis), λ = 0.01", Dataset("box-l0.01", 0.01, None)),
    3: Row("box + σ_min ≥ 0.1", "whole joint box, conditioning rule min_sigma 0.1 only, λ = 0.01",
           Dataset("box-minsigma0.1-l0.01", 0.01, "{min_sigma: 0.1}")),
    4: Row("q6 kept", "params.yaml region, λ = 0.01, invariant q6 kept as an input", REGION_001,
           ("drop_invariant_inputs=false",)),
    5: Row("λ = 0.1", "params.yaml region, λ = 0.1", Dataset("region-l0.1", 0.1, "params")),
}


def int_list(text: str) -> list[int]:
    """'1,4' → [1, 4]; every value must be a row number."""
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        values = []
    if not values or any(v not in ROWS for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated row numbers out of {sorted(ROWS)}, got {text!r}")
    return values


def family_list(text: str) -> list[str]:
    """'mlp,rbf' → ['mlp', 'rbf']; only the families this bench knows."""
    values = [v.strip() for v in text.split(",") if v.strip()]
    if not values or any(v not in FAMILIES for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated families out of {', '.join(FAMILIES)}, "
                                         f"got {text!r}")
    return values


class Runner:
    """Runs ``ikpipe`` steps one at a time, logging each to WORK/logs/<name>.log; skips finished ones.

    A step is finished when its output exists and WORK/logs/<name>.json records the same command and
    the same ikpipe package (anything else, e.g. other params or code, is an error rather than a
    silent reuse of stale outputs).
    """

    def __init__(self, work: Path):
        self.logs = work / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)
        self.steps: dict[str, dict] = {}
        where = "import ikpipe, os; print(os.path.dirname(ikpipe.__file__))"
        self.package = subprocess.run([*IKPIPE[:-2], "-c", where], check=True, capture_output=True,
                                      text=True).stdout.strip()

    def run(self, name: str, args: list[str], done: Path) -> dict:
        shown = shlex.join(["ikpipe", *args])
        record_path = self.logs / f"{name}.json"
        if done.exists() and record_path.exists():
            record = json.loads(record_path.read_text())
            if record["command"] != shown or record.get("ikpipe") != self.package:
                sys.exit(f"{done} was made by another command or code:\n  {record['command']}  "
                         f"[{record.get('ikpipe')}]\nnot\n  {shown}  [{self.package}]\ndelete it or use another --work")
            self.steps[name] = {**record, "skipped": True}
            print(f"[skip] {name} ({done} exists)", file=sys.stderr, flush=True)
            return self.steps[name]
        print(f"[run ] {name}: {shown}", file=sys.stderr, flush=True)
        log = self.logs / f"{name}.log"
        start = time.perf_counter()
        with log.open("w") as handle:
            handle.write(f"$ {shown}\n")
            handle.flush()
            rc = subprocess.call([*IKPIPE, *args], stdout=handle, stderr=subprocess.STDOUT)
        wall = time.perf_counter() - start
        if rc != 0 or not done.exists():
            tail = "".join(log.read_text().splitlines(keepends=True)[-15:])
            sys.exit(f"step {name} failed (exit {rc}, {wall:.0f} s); log {log}:\n{tail}")
        record = {"command": shown, "ikpipe": self.package, "wall_s": wall}
        record_path.write_text(json.dumps(record, indent=1) + "\n")
        self.steps[name] = {**record, "skipped": False}
        print(f"[done] {name} in {wall:.0f} s", file=sys.stderr, flush=True)
        return self.steps[name]


def sample_step(runner: Runner, work: Path, data: Dataset, params: Path) -> Path:
    out = work / "data" / f"{data.name}.h5"
    out.parent.mkdir(parents=True, exist_ok=True)
    args = ["sample", ROBOT, *SAMPLE_ARGS, "--damping", str(data.damping)]
    if data.region == "params":
        args += ["--params", str(params)]
    elif data.region is not None:
        args += ["--region", data.region]
    runner.run(f"sample-{data.name}", args + ["--out", str(out)], out)
    return out


def dls_step(runner: Runner, work: Path, damping: float, dataset: Path, params: Path) -> Path:
    out = work / "dls" / f"l{damping:g}" / "eval"
    args = ["eval-dls", ROBOT, "--data", str(dataset), "--out", str(out), "--params", str(params),
            "--no-plots", "--no-mlflow"]
    runner.run(f"eval-dls-l{damping:g}", args, out / "eval.json")
    return out


def model_steps(runner: Runner, work: Path, number: int, row: Row, family: str, dataset: Path,
                params: Path) -> Path:
    out = work / f"row{number}" / family
    sets = [arg for s in (*FAMILY_SETS[family], *row.sets) for arg in ("--set", s)]
    runner.run(f"train-row{number}-{family}",
               ["train", ROBOT, family, "--data", str(dataset), "--out", str(out), "--params", str(params), *sets],
               out / "model" / "model.json")
    runner.run(f"eval-row{number}-{family}",
               ["eval", ROBOT, family, "--model", str(out / "model"), "--data", str(dataset), "--out",
                str(out / "eval"), "--params", str(params), "--no-plots", "--no-mlflow"],
               out / "eval" / "eval.json")
    return out


def read_json(path: Path) -> dict:
    return json.loads(path.read_text())


def figures(out: Path) -> dict:
    """The table's figures of one row × family from its train_metrics.json and eval/metrics.json."""
    train, ev = read_json(out / "train_metrics.json"), read_json(out / "eval" / "metrics.json")
    t = TRAJECTORY
    lin = f"{t}.open.pinv_lin_err_max"
    return {
        "train_wall_s": train.get("wall_time_s"),
        "test_max_abs": train.get("test_max_abs"),
        "open_pos_err_max_ratio": ev.get(f"{t}.open.pos_err_max_ratio"),
        "closed_pos_err_max_ratio": ev.get(f"{t}.closed.pos_err_max_ratio"),
        "open_pos_err_max": ev.get(f"{t}.open.pos_err_max"),
        "open_pinv_err_max": ev.get(lin, ev.get(f"{t}.open.pinv_err_max")),
        "open_pinv_err_key": lin if lin in ev else f"{t}.open.pinv_err_max",
        "suite_open_p95_ratio": ev.get("suite.open.pos_err_max_p95_ratio"),
        "suite_closed_p95_ratio": ev.get("suite.closed.pos_err_max_p95_ratio"),
        "epochs": train.get("epochs"),
        "stop_reason": train.get("stop_reason"),
    }


def fmt(value, digits: int = 3) -> str:
    if value is None:
        return "—"
    if isinstance(value, float) and digits == 0:
        return f"{value:.0f}"
    return f"{value:.{digits}g}"


def default_mlp_epochs(params: Path) -> object:
    """train.mlp epochs of the params for titan2 (by_robot over the family's own), for the caption."""
    mlp = ((yaml.safe_load(params.read_text()) or {}).get("train") or {}).get("mlp") or {}
    return ((mlp.get("by_robot") or {}).get(ROBOT) or {}).get("epochs", mlp.get("epochs", "?"))


def markdown(results: dict, dls: dict, params: Path, unit: str, package: str) -> str:
    head = ["row", "family", "train wall s", "test max\\|J† err\\|", f"{TRAJECTORY} open pos / DLS",
            f"{TRAJECTORY} closed pos / DLS", f"{TRAJECTORY} open pos max ({unit})", f"{TRAJECTORY} open J† err max",
            "suite open p95 / DLS", "suite closed p95 / DLS"]
    lines = [f"**titan2 ablation of the default preset** (15,000 samples, seed 0; mlp trained with "
             f"`--set epochs=60` on every row, the default preset trains {default_mlp_epochs(params)} epochs; "
             f"rbf as in the params; ratios are model ÷ exact DLS at the row's λ)", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    fallback = False
    for number, row in results.items():
        for family, f in row["families"].items():
            fallback |= not f["open_pinv_err_key"].endswith("pinv_lin_err_max")
            cells = [f"{number} {row['label']}", family, fmt(f["train_wall_s"], 0), fmt(f["test_max_abs"]),
                     fmt(f["open_pos_err_max_ratio"]), fmt(f["closed_pos_err_max_ratio"]),
                     fmt(f["open_pos_err_max"]), fmt(f["open_pinv_err_max"]), fmt(f["suite_open_p95_ratio"]),
                     fmt(f["suite_closed_p95_ratio"])]
            lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    which = ("every element (`pinv_err_max`; the metrics have no `pinv_lin_err_max`)" if fallback
             else "its linear columns (`pinv_lin_err_max`)")
    lines.append(f"J† err column: {which}. Suite columns: \"—\" where the metrics have no `suite.*` figures.")
    lines += ["", f"**Exact DLS on {TRAJECTORY}** (its own drift, the ratios' denominators):", "",
              f"| λ | open pos max ({unit}) | open drift ‖pos‖ max ({unit}) | closed pos max ({unit}) |",
              "|---|---|---|---|"]
    for damping, d in dls.items():
        lines.append(f"| {damping:g} | {fmt(d['open_pos_err_max'])} | {fmt(d['open_pos_err_norm_max'])} | "
                     f"{fmt(d['closed_pos_err_max'])} |")
    lines += ["", f"Commands of each row (ikpipe package: `{package}`):", ""]
    for number, row in results.items():
        lines.append(f"{number}. {row['label']} — {row['what']}:")
        lines.append("   ```")
        lines += [f"   {cmd}" for cmd in row["commands"]]
        lines.append("   ```")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("/tmp/ikpipe-ablation"), help="datasets, models, logs")
    parser.add_argument("--families", type=family_list, default=list(FAMILIES), help="comma-separated: mlp,rbf")
    parser.add_argument("--rows", type=int_list, default=list(ROWS), help="comma-separated row numbers 1-5")
    parser.add_argument("--params", type=Path, default=Path("params.yaml"), help="params.yaml of the study")
    parser.add_argument("--out", type=Path, default=None, help="write the figures as JSON")
    args = parser.parse_args()

    start = time.perf_counter()
    params = args.params.resolve()
    if not params.is_file():
        parser.error(f"--params {args.params}: no such file")
    work = args.work.resolve()
    runner = Runner(work)

    datasets: dict[str, Path] = {}
    dls_dirs: dict[float, Path] = {}
    results = {}
    for number in sorted(args.rows):
        row = ROWS[number]
        if row.dataset.name not in datasets:
            datasets[row.dataset.name] = sample_step(runner, work, row.dataset, params)
        dataset = datasets[row.dataset.name]
        if row.dataset.damping not in dls_dirs:
            dls_dirs[row.dataset.damping] = dls_step(runner, work, row.dataset.damping, dataset, params)
        outs = {family: model_steps(runner, work, number, row, family, dataset, params) for family in args.families}
        names = [f"sample-{row.dataset.name}",
                 *[f"{step}-row{number}-{family}" for family in args.families for step in ("train", "eval")],
                 f"eval-dls-l{row.dataset.damping:g}"]
        results[number] = {"label": row.label, "what": row.what, "dataset": str(dataset),
                           "damping": row.dataset.damping, "commands": [runner.steps[n]["command"] for n in names],
                           "families": {family: figures(out) for family, out in outs.items()}}

    dls = {}
    for damping, out in dls_dirs.items():
        ev = read_json(out / "metrics.json")
        dls[damping] = {"open_pos_err_max": ev.get(f"{TRAJECTORY}.open.pos_err_max"),
                        "open_pos_err_norm_max": ev.get(f"{TRAJECTORY}.open.pos_err_norm_max"),
                        "closed_pos_err_max": ev.get(f"{TRAJECTORY}.closed.pos_err_max")}
    unit = read_json(next(iter(dls_dirs.values())) / "eval.json").get("length_unit", "")

    print(markdown(results, dls, params, unit, runner.package))
    total = time.perf_counter() - start
    steps_s = sum(s["wall_s"] for s in runner.steps.values())
    print(f"\nwall time of this run: {total:.0f} s; of all steps when they ran: {steps_s:.0f} s "
          f"({sum(1 for s in runner.steps.values() if s['skipped'])} of {len(runner.steps)} skipped now)")
    if args.out:
        doc = {"robot": ROBOT, "trajectory": TRAJECTORY, "params": str(params), "work": str(work),
               "ikpipe": runner.package,
               "families": args.families, "family_sets": {f: list(FAMILY_SETS[f]) for f in args.families},
               "length_unit": unit, "rows": results, "dls": {f"{k:g}": v for k, v in dls.items()},
               "steps": runner.steps, "wall_s": total, "steps_wall_s": steps_s}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
