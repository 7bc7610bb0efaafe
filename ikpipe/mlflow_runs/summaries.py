"""What a run shows, computed from the stages' metric dictionaries without MLflow: a few headline
metrics with their units in their names, and one-line descriptions."""

from __future__ import annotations


def headline_metric(length_unit: str) -> str:
    """The metric a robot's runs are ranked by: the suite's open-loop p95 position error in its unit."""
    return f"suite_open_pos_err_max_p95_{unit_suffix(length_unit)}"


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and value == value \
        and abs(value) != float("inf")


def unit_suffix(length_unit: str) -> str:
    """A robot's length unit as a metric-name suffix: "m", "mm", "inch"."""
    return "".join(c if c.isalnum() else "_" for c in length_unit).strip("_") or "length"


def train_summary(metrics: dict) -> dict[str, float]:
    """The MLflow metrics of a training from ``metrics`` (train_metrics.json's content): J† errors in the
    label units (``*_label_units``: the dataset's J†, 1/length for position rows), the errors of the
    normalised labels the fit minimises (``*_normalised``: mean over sub-models, where the family
    reports them), epochs and wall time in seconds. None values are left out when logged."""
    groups = [g for g in metrics.get("groups") or [] if isinstance(g, dict)]

    def mean(*keys):
        values = [next((g[k] for k in keys if is_number(g.get(k))), None) for g in groups]
        values = [v for v in values if v is not None]
        return sum(values) / len(values) if values else None

    return {"train_mse_label_units": metrics.get("train_mse"), "val_mse_label_units": metrics.get("val_mse"),
            "test_mse_label_units": metrics.get("test_mse"),
            "test_max_abs_err_label_units": metrics.get("test_max_abs"),
            "train_mse_normalised": mean("train_mse_normalised"),
            "val_mse_normalised": mean("val_mse_normalised", "val_mse"),
            "epochs": metrics.get("epochs"), "train_wall_time_s": metrics.get("wall_time_s")}


def fit_curve(metrics: dict) -> dict[str, float]:
    """The per-step MLflow metrics of one fit step (a family's callback ``metrics``, errors of the
    normalised labels): ``fit.train_mse_normalised``, ``fit.val_rmse_normalised``, ..."""
    return {f"fit.{k}_normalised": v for k, v in metrics.items()
            if k.partition("_")[0] in ("train", "val") and k.partition("_")[2] in ("mse", "rmse")}


def _median(values: list[float]) -> float | None:
    values = sorted(v for v in values if is_number(v))
    if not values:
        return None
    mid = len(values) // 2
    return values[mid] if len(values) % 2 else (values[mid - 1] + values[mid]) / 2


def trajectory_names(metrics: dict) -> list[str]:
    """The named trajectories of an evaluation's ``metrics`` (``<name>.open.pos_err_max`` keys)."""
    return sorted({k.split(".")[0] for k in metrics if k.endswith((".open.pos_err_max", ".closed.pos_err_max"))}
                  - {"suite"})


def eval_summary(metrics: dict, length_unit: str, dls: bool = False) -> dict[str, float]:
    """The MLflow metrics of an evaluation from its ``metrics`` (metrics.json and timing.json together):
    the largest position error of each named trajectory, open and closed loop
    (``<name>_<loop>_pos_err_max_<unit>``), the suite's 95th percentile of the per-path largest
    error (``suite_<loop>_pos_err_max_p95_<unit>``), the model's time per step (``step_time_us``,
    median over the trajectories) and the steps outside the working region, and the ratios to the DLS
    (``*_ratio_to_dls``: < 1 is better than the DLS). The DLS's own evaluation (``dls`` True) is the
    yardstick: its ratios are 1, so that its row of a runs table sorted or compared by a ratio reads 1."""
    unit = unit_suffix(length_unit)
    out = {}
    for name in trajectory_names(metrics):
        for loop in ("open", "closed"):
            out[f"{name}_{loop}_pos_err_max_{unit}"] = metrics.get(f"{name}.{loop}.pos_err_max")
    for loop in ("open", "closed"):
        out[f"suite_{loop}_pos_err_max_p95_{unit}"] = metrics.get(f"suite.{loop}.pos_err_max_p95")
        out[f"suite_{loop}_pos_err_max_p95_ratio_to_dls"] = 1.0 if dls else metrics.get(
            f"suite.{loop}.pos_err_max_p95_ratio")
    names = sorted({k.split(".")[0] for k in metrics if k.endswith(".time.model_us")})
    out["step_time_us"] = _median([metrics[f"{n}.time.model_us"] for n in names])
    out["step_time_ratio_to_dls"] = 1.0 if dls else _median([
        1 / metrics[f"{n}.time.chol_over_model"] for n in names
        if is_number(metrics.get(f"{n}.time.chol_over_model")) and metrics[f"{n}.time.chol_over_model"] > 0])
    outside = [v for k, v in metrics.items() if k.endswith(".outside_steps") and is_number(v)]
    out["outside_region_steps"] = sum(outside) if outside else None
    return out


def export_summary(fmt: str, report: dict) -> dict[str, float]:
    """The MLflow metric of an export in format ``fmt``: the largest relative error of its
    verification checks (``export_<fmt>_max_rel_err``; each check's figure is in verification.json)."""
    errors = [c["max_relative_error"] for c in report["checks"] if not c["what"].endswith("status")]
    return {f"export_{fmt}_max_rel_err": max(errors) if errors else None}


def train_note(metrics: dict) -> str:
    """A training's one-line description."""
    test = metrics.get("test_mse")
    score = f"test MSE {test:.3g} (label units)" if is_number(test) else "no test split"
    return (f"{metrics.get('robot')} {metrics.get('family')}: trained, {score}, {metrics.get('epochs')} epochs "
            f"({metrics.get('stop_reason')}), {metrics.get('wall_time_s', 0):.1f} s; not evaluated yet")


def eval_note(robot: str, family: str, metrics: dict, length_unit: str, *, reference: bool = False) -> str:
    """An evaluation's one-line description: the suite's p95 position error (its ratio to the DLS), or
    without a suite the worst named trajectory, and the time per step; ``reference``: the evaluation
    is the exact DLS reference's own."""
    summary = eval_summary(metrics, length_unit, dls=reference)
    unit = unit_suffix(length_unit)
    parts = []
    for loop in ("open", "closed"):
        value = summary.get(f"suite_{loop}_pos_err_max_p95_{unit}")
        what = "suite p95"
        if not is_number(value):
            value = max((v for k, v in summary.items() if k.endswith(f"_{loop}_pos_err_max_{unit}") and is_number(v)),
                        default=None)
            what = "worst trajectory"
        if not is_number(value):
            continue
        ratio = summary.get(f"suite_{loop}_pos_err_max_p95_ratio_to_dls") \
            if what == "suite p95" and not reference else None
        versus = f" ({ratio:.3g}x the DLS)" if is_number(ratio) else ""
        parts.append(f"{loop} loop {what} {value:.3g} {length_unit}{versus}")
    step = summary.get("step_time_us")
    who = "exact DLS reference (the yardstick: its ratios to the DLS are 1)" if reference else family
    return (f"{robot} {who}: max position error, {', '.join(parts) or 'none tracked'}"
            + (f"; {step:.3g} us per step" if is_number(step) else ""))


def headline_figures(metrics: dict, length_unit: str) -> str:
    """The suite's p95 position errors among a run's MLflow ``metrics``, rounded, with the unit and the
    ratio to the exact DLS: "suite p95 of the max position error open loop 0.0171 m (1.02x the exact
    DLS), closed loop …" ("not evaluated" without them)."""
    figures = []
    for loop in ("open", "closed"):
        value = metrics.get(f"suite_{loop}_pos_err_max_p95_{unit_suffix(length_unit)}")
        ratio = metrics.get(f"suite_{loop}_pos_err_max_p95_ratio_to_dls")
        if is_number(value):
            figures.append(f"{loop} loop {value:.3g} {length_unit}"
                           + (f" ({ratio:.3g}x the exact DLS)" if is_number(ratio) else ""))
    return f"suite p95 of the max position error {', '.join(figures)}" if figures else "not evaluated"


def registered_description(robot: str, kinematics_hash: str, region: str, version_note: str) -> str:
    """A registered model's description: the robot and its robot file (kinematics hash), the working
    region in words, then ``version_note`` (which version is what, with its figures)."""
    return (f"Learned J+ of {robot} (robot file kinematics hash {kinematics_hash[:12]}); working region: "
            f"{region}. {version_note}.")
