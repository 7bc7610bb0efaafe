"""``ikpipe sweep``: a hyper-parameter search of one family on one robot's dataset, on Ray Tune.

The stage of ``ikpipe sweep`` (no DVC stage runs it): it reads params through :mod:`ikpipe.params`,
checks its inputs (:mod:`.inputs`), scores trials as :mod:`.train` does and logs through
:mod:`ikpipe.mlflow_runs`; the CLI calls :func:`run_sweep`. Ray runs in-process
(local, no setup) or joins a cluster by address. The dataset is read once by the driver and
handed to every trial through Ray's object store (``tune.with_parameters``): never re-sampled,
and no shared file system needed. A trial fits the family exactly as ``ikpipe train`` does with
params.yaml's ``train.<family>`` (its ``by_robot.<robot>`` entries merged) plus the trial's
values, on ``cpus_per_trial`` threads, and is one child MLflow run of the sweep's parent run.
Optuna (through Ray Tune) chooses the values; a space of ``grid`` dimensions only runs the
whole grid. The MLP reports its validation error per epoch, and there ASHA stops poor trials
early. The best values are written as a params file (:func:`best_params`).

The space file's language is :mod:`ikpipe.search_space`.
"""

from __future__ import annotations

import os
import signal
import socket
import tempfile
import threading
import time
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path
from unittest.mock import patch

import yaml

from .. import mlflow_runs
from ..dataset import dataset_region, read_attrs
from ..errors import IkpipeError
from ..evaluation import DLSReference, EvalPlan, evaluate, plan, reference_tracks
from ..fileio import check_can_create, check_replaceable, file_sha256, write_text_atomic
from ..interrupts import raise_if_interrupted, received
from ..kinematics import Robot
from ..models import get_family
from ..fitting import check_fit_memory, check_train_size, split_arrays, split_metrics
from ..params import eval_settings, read_params, train_hyper
from ..region import Region
from ..sampling import check_seed
from ..search_space import Dimension, best_params, check_space, describe, grid_size, load_space, trial_values, tune_space
from . import to_stderr
from .inputs import check_made_for

OBJECTIVES = {"val_mse": "the validation split's MSE of the J† elements (label units)",
              "suite_p95": "the generalisation suite's open-loop p95 of each path's largest position error "
                           "(robot length unit; eval.suite of the params file)"}
"""What a sweep can minimise. For ``suite_p95`` the driver tracks the suite's paths with the exact
DLS once (:func:`_suite_inputs`) and every trial tracks them open loop with its model."""

EPOCH_METRIC = "epoch_val_mse_normalised"
"""The per-epoch validation error a trial reports where its family has one (ASHA's metric)."""


def _threads(count: int) -> None:
    """Keep a trial's numerics on ``count`` threads (the BLAS, and torch where it is installed), the CPUs
    Ray gave it."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(count)
    try:
        import torch
    except ImportError:   # torch is optional: only the MLP's Adam trainer uses it
        return
    torch.set_num_threads(count)


def _trial(config: dict, payload: dict) -> None:
    """One Tune trial (a Ray worker): fit the family with the trial's values on the shared data,
    as ``ikpipe train`` fits it, log the child MLflow run, report the objective."""
    from ray import tune

    _threads(payload["cpus"])
    robot = Robot.from_yaml_text(payload["robot_yaml"], payload["robot_source"])
    region = None if payload["region"] is None else Region.from_dict(payload["region"], robot.dof)
    values = trial_values(payload["space"], config)
    family = get_family(payload["family"])
    # a family that fits in processes (workers) gets the trial's CPUs unless the params give its workers
    processes = {"workers": payload["cpus"]} if "workers" in family.Hyper.model_fields else {}
    model = family(**{**processes, **payload["hyper"], **values})
    xy = payload["xy"]
    model.check_hyper(robot=robot)
    check_fit_memory(model, robot, len(xy["train"][0]))   # as train checks it: a trial too big fails alone
    name = f"{robot.name}-{payload['family']}-{tune.get_context().get_trial_id()}"
    with mlflow_runs.start_trial_run(payload["uri"], payload["parent"], name, {"family": payload["family"],
                                     **model.hyper.as_dict()}) as run:
        seen = {"epochs": 0, "val": None}   # the MLP's epochs reported and its last validation error

        def on_step(step, metrics):
            seen["val"] = metrics.get("val_mse", seen["val"])
            # one network's validation error per epoch (MLP): what ASHA compares between trials
            if payload["asha"] and "val_mse" in metrics and "system" not in metrics:
                seen["epochs"] += 1
                tune.report({EPOCH_METRIC: float(metrics["val_mse"]), payload["objective"]: None,
                             "mlflow_run_id": run.run_id})

        start = time.perf_counter()
        try:
            model.fit(*xy["train"], val=xy["val"], callback=on_step, robot=robot, dataset_hash=payload["digest"],
                      region=region, damping=payload["damping"])
        except SystemExit:   # how Tune's report ends a trial its scheduler stops: a finished, shorter fit
            run.describe(f"stopped early by Tune's scheduler (ASHA) after {seen['epochs']} epoch(s), validation "
                         f"MSE (normalised) {seen['val']:.4g}")
            return
        metrics = {**split_metrics(model, xy), "wall_time_s": time.perf_counter() - start}
        if payload["suite"] is not None:
            suite_plan, reference, tracks = payload["suite"]
            found, _ = evaluate(model.predict, suite_plan, reference, timing=False, tracks=tracks)
            metrics["suite_p95"] = found["suite.open.pos_err_max_p95"]
        run.log_metrics(mlflow_runs.train_summary(metrics))
        try:
            tune.report({EPOCH_METRIC: seen["val"], payload["objective"]: metrics[payload["objective"]],
                         "mlflow_run_id": run.run_id})
        except SystemExit:   # stopped as this last result arrived: it is the trial's result all the same
            pass


def _suite_inputs(robot: Robot, doc: dict, damping: float, region: Region | None, source: str) -> tuple:
    """What a trial needs to score ``suite_p95``: the params' eval plan for ``robot`` reduced to the
    suite in open loop (no named trajectories), the exact DLS reference (λ ``damping``, the working
    ``region``) and its tracks (computed here, once).
    IkpipeError when the params give the robot no suite."""
    full = plan(robot, eval_settings(doc, source), source)
    if full.suite is None:
        raise IkpipeError(f"--objective suite_p95 needs the generalisation suite: {source} gives "
                          f"eval.suite.count 0 for {robot.name}; set a count > 0 or use --objective val_mse")
    suite_plan = EvalPlan(full.settings, ["open"], full.gain, [], full.suite, full.dls_null_space)
    reference = DLSReference(robot, damping, region)
    return suite_plan, reference, reference_tracks(suite_plan, reference)


def _progress_callback(total: int, space: dict, objective: str, progress: Callable[[str], None]):
    """A Tune callback printing one line per ended trial (``trial i/N``, its values, objective, best so
    far) and keeping each trial's outcome (``outcomes``: trial id → dict)."""
    from ray.tune import Callback

    class Lines(Callback):
        def __init__(self, total, space, objective, progress):   # arguments: no closure for Tune to save
            self.total, self.space, self.objective, self.progress = total, space, objective, progress
            self.outcomes, self.best = {}, None

        def __getstate__(self):   # Tune saves its callbacks; the terminal's writer stays here
            return {k: v for k, v in self.__dict__.items() if k != "progress"}

        def _line(self, trial, text: str) -> None:
            values = trial_values(self.space, trial.config)
            self.outcomes[trial.trial_id]["values"] = values
            best = "" if self.best is None else f"; best {self.best[0]:.6g} (trial {self.best[1]})"
            self.progress(f"trial {len(self.outcomes)}/{self.total}: {describe(values, self.space)}: {text}{best}")

        def on_trial_complete(self, iteration, trials, trial, **info):
            result = trial.last_result or {}
            score = result.get(self.objective)
            outcome = {"run_id": result.get("mlflow_run_id"), "score": score, "status": "FINISHED"}
            self.outcomes[trial.trial_id] = outcome
            if score is None:   # ASHA stopped it: the last report was an epoch's
                epochs = result.get("training_iteration")
                outcome["reason"] = f"stopped early by ASHA after {epochs} epoch(s)"
                self._line(trial, f"stopped early after {epochs} epoch(s)")
                return
            if self.best is None or score < self.best[0]:
                self.best = (score, len(self.outcomes))
            self._line(trial, f"{self.objective} {score:.6g}")

        def on_trial_error(self, iteration, trials, trial, **info):
            error = trial.get_error()   # a TuneError holding the trial's traceback: its last line says what
            lines = [line for line in str(error or "").splitlines() if line.strip()]
            reason = " ".join((lines[-1] if lines else "the trial raised").split())[:300]
            self.outcomes[trial.trial_id] = {"run_id": (trial.last_result or {}).get("mlflow_run_id"),
                                             "score": None, "status": "FAILED", "reason": reason}
            self._line(trial, "failed")

    return Lines(total, space, objective, progress)


def _start_ray(address: str | None) -> bool:
    """Connect to the cluster at ``address`` or start Ray in-process on this machine's CPUs; True when
    this call started the connection (and so shuts it down)."""
    import logging

    import ray

    if ray.is_initialized():
        return False
    host, colon, port = (address or "").rpartition(":")
    if colon and port.isdigit() and "://" not in address:
        try:   # Ray itself retries an unreachable head for minutes
            socket.create_connection((host, int(port)), timeout=5).close()
        except OSError as exc:
            raise IkpipeError(f"the Ray cluster at {address} does not answer ({exc.strerror or exc}); start it with "
                              "`ray start --head` and give the address it prints, or leave out --address") from None
    options = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING,
               "configure_logging": True}
    try:
        with _own_signal_handlers():
            if address is None:
                ray.init(num_cpus=os.cpu_count() or 1, **options)
            else:
                ray.init(address=address, **options)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise IkpipeError(f"cannot connect to the Ray cluster at {address!r} ({' '.join(str(exc).split())[:200]}); "
                          "start it with `ray start --head`, or leave out --address to run here") from None
    except BaseException:   # interrupted while Ray starts: the processes it started so far are stopped
        ray.shutdown()
        raise
    return True


@contextmanager
def _own_signal_handlers():
    """Keep this process's handlers of SIGTERM, SIGHUP and SIGINT (ikpipe's: an interrupt ends the
    command through its cleanup, exit 128 + signal) while Ray starts: ``ray.init`` replaces SIGTERM's
    with ``sys.exit(15)`` and its core worker installs a handler that prints a stack dump and aborts
    (exit 134), leaving the sweep's runs RUNNING."""
    import ray._private.ray_constants
    import ray._private.utils

    main = threading.current_thread() is threading.main_thread()
    signums = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)
    saved = {signum: signal.getsignal(signum) for signum in signums} if main else {}
    # the core worker's handler is installed during ray.init (the driver's: the attribute; the
    # workers': the environment they inherit), where a SIGTERM would still meet it
    with patch.object(ray._private.utils, "set_sigterm_handler", lambda handler: None), \
            patch.object(ray._private.ray_constants, "RAY_DISABLE_FAILURE_SIGNAL_HANDLER", True), \
            patch.dict(os.environ, {"RAY_DISABLE_FAILURE_SIGNAL_HANDLER": "1"}):
        try:
            yield
        finally:
            for signum, handler in saved.items():
                if handler is not None:   # None: a handler not set from Python, which cannot be restored
                    signal.signal(signum, handler)


def _check_counts(trials: int | None, size: int | None, seed: int, cpus_per_trial: int,
                  max_concurrent: int | None) -> int:
    """The number of trials (``size``: of an all-grid space), with the seed and CPU counts checked."""
    if size is not None:
        if trials not in (None, size):
            raise IkpipeError(f"the space is a grid of {size} points; give --trials {size} or leave it out")
        trials = size
    if trials is None:   # only an all-grid space has a number of trials of its own
        raise IkpipeError("give --trials N, the number of trials to run (the space is not an all-grid one, "
                          "whose size would be the number)")
    if trials < 1:
        raise IkpipeError(f"--trials must be a positive number of trials, got {trials!r}")
    check_seed(seed, "--seed", bits=32)   # Optuna's sampler seeds a numpy RandomState
    for what, value in (("--cpus-per-trial", cpus_per_trial), ("--max-concurrent", max_concurrent)):
        if value is not None and value < 1:
            raise IkpipeError(f"{what} must be >= 1, got {value}")
    return trials


def _sweep_data(data: Path, robot: Robot, family: str, min_train: int) -> tuple[dict, dict]:
    """The attributes and split arrays of dataset ``data``, checked: made for ``robot``, a train split
    of at least ``min_train`` samples (``family``'s fewest) and a val split to score the trials on."""
    if not data.exists():
        raise IkpipeError(f"dataset {data} does not exist; make it with `dvc repro sample@{robot.name}` or "
                          f"`ikpipe sample {robot.name} --params params.yaml --out {data}`")
    attrs = read_attrs(data)
    check_made_for(robot, "dataset", data, robot_name=attrs.get("robot"), kinematics_hash=attrs.get("kinematics_hash"))
    xy = split_arrays(data, robot)
    check_train_size(data, family, len(xy["train"][0]), min_train)
    if len(xy["val"][0]) == 0:
        raise IkpipeError(f"dataset {data} has an empty val split; a sweep trains on train and scores on val: "
                          "sample with both fractions > 0")
    return attrs, xy


def run_sweep(robot: Robot, family: str, data: Path, space_path: Path, *, trials: int | None,
              params_path: Path | None = None, out: Path = Path("best.yaml"), address: str | None = None,
              max_concurrent: int | None = None, cpus_per_trial: int = 1, objective: str = "val_mse",
              seed: int = 0, progress: Callable[[str], None] = to_stderr) -> dict:
    """Sweep ``family``'s hyper-parameters on dataset ``data`` for ``robot``: ``trials`` trials chosen
    by Optuna (all-grid space: the whole grid, ``trials`` None or its size), ``max_concurrent`` at once
    (None: as many as the CPUs allow), each on ``cpus_per_trial`` CPUs; minimise ``objective`` (of
    :data:`OBJECTIVES`). Writes the best trial's params file to ``out`` (:func:`best_params`) and
    returns ``{"best": values, "score", "trials": outcomes, "parent_run_id", "out"}``.

    Bad input (space, dataset, counts, the MLflow store, a cluster that does not answer) is refused
    before any trial runs. Every trial is a child run of one parent MLflow run; each ends FINISHED
    (ASHA's early stops too, tagged with the reason) or FAILED with its reason. An interrupt (SIGTERM,
    SIGHUP, Ctrl-C) stops the trials, ends the parent run and every unfinished trial's run KILLED and
    exits as the other stages do (128 + signal, 130)."""
    if objective not in OBJECTIVES:
        raise IkpipeError(f"--objective {objective!r} is not available; choose "
                          + ", ".join(f"{k} ({v})" for k, v in OBJECTIVES.items()))
    space = load_space(space_path, family)
    size = grid_size(space)
    trials = _check_counts(trials, size, seed, cpus_per_trial, max_concurrent)
    doc = read_params(params_path)
    hyper = train_hyper(doc, family, robot.name, {})
    model = get_family(family)(**hyper)
    model.check_hyper(robot=robot)
    check_space(space, family, hyper, robot)
    uri = mlflow_runs.check_store(create=True)
    check_can_create(Path(out).resolve().parent)   # before the trials, not after them
    check_replaceable(out, "sweep result")
    data = Path(data)
    attrs, xy = _sweep_data(data, robot, family, model.min_train_samples)
    asha = family == "mlp" and len(model.resolve_groups(robot.dof, robot.task_dim)) == 1
    digest = file_sha256(data)
    region = dataset_region(data, robot.dof)
    damping = float(attrs["damping"])
    suite = (_suite_inputs(robot, doc, damping, region, str(params_path or "params.yaml"))
             if objective == "suite_p95" else None)
    settings = {"family": family, "objective": objective, "trials": trials, "seed": seed,
                "cpus_per_trial": cpus_per_trial, "max_concurrent": max_concurrent, "asha": asha,
                "space": {k: (d.__dict__ if isinstance(d, Dimension) else d) for k, d in space.items()}}
    started = _start_ray(address)
    try:
        import ray

        cpus = ray.cluster_resources().get("CPU", 0)
        if cpus_per_trial > cpus:   # Tune would wait for such a node for ever
            raise IkpipeError(f"--cpus-per-trial {cpus_per_trial} is more than the {cpus:g} CPUs of the Ray "
                              f"{'cluster' if address else 'machine'}; give at most {cpus:g}")
        with mlflow_runs.start_sweep_run(robot.name, family, settings, mlflow_runs.robot_tags(robot, region),
                                         {"dataset": str(data), "dataset_hash": digest}) as parent:
            payload = {"cpus": cpus_per_trial, "robot_yaml": robot.source_text, "robot_source": str(robot.name),
                       "region": None if region is None else region.to_dict(), "space": space, "hyper": hyper,
                       "family": family, "xy": xy, "digest": digest, "damping": damping, "uri": uri,
                       "parent": parent.record,
                       "objective": objective, "asha": asha, "suite": suite}
            lines = _progress_callback(trials, space, objective, progress)
            lost = ("FAILED", "its trial ended without a result (worker lost)")
            try:
                _tune(payload, space, trials, size is not None, asha, max_concurrent, cpus_per_trial, seed, lines)
            except (KeyboardInterrupt, SystemExit) as exc:
                how = received() or ("Ctrl-C" if isinstance(exc, KeyboardInterrupt) else f"exit {exc.code}")
                lost = ("KILLED", f"the sweep was interrupted ({how})")
                if started:   # the trials stopped first, so that no trial starts or ends a run once they are closed
                    ray.shutdown()
                raise_if_interrupted()   # Ray turns a signal's exception met while it waits into SystemExit(1)
                raise
            finally:   # what the trials could not close (ASHA's stops, lost workers, an interrupt)
                closed = {o["run_id"]: (o["status"], o.get("reason", "")) for o in lines.outcomes.values()
                          if o.get("run_id")}
                mlflow_runs.close_trial_runs(uri, parent.run_id, closed, lost)
            best = _write_best(out, doc, robot.name, family, objective, trials, lines.outcomes, parent.run_id)
            parent.log_sweep_result(objective, best["score"], best["values"], best["run_id"], lines.outcomes)
    finally:
        if started:
            ray.shutdown()
    return {"best": best["values"], "score": best["score"], "trials": lines.outcomes,
            "parent_run_id": parent.run_id, "out": out}


def _write_best(out: Path, doc: dict, robot: str, family: str, objective: str, trials: int, outcomes: dict,
                parent_run_id: str) -> dict:
    """Write the best scored trial's params file to ``out`` (:func:`best_params`, with a header saying
    how to apply it) and return that trial's outcome; IkpipeError when no trial finished."""
    scored = [o for o in outcomes.values() if o["score"] is not None]
    if not scored:
        reasons = "; ".join(sorted({o.get("reason", "") for o in outcomes.values()}))[:400]
        raise IkpipeError(f"no trial of the sweep finished ({reasons or 'none ran'}); check the space "
                          "and the family's hyper-parameters")
    best = min(scored, key=lambda o: o["score"])
    header = (f"# ikpipe sweep {robot} {family}: the best of {trials} trials, {objective} "
              f"{best['score']!r} (MLflow run {best['run_id']}, sweep {parent_run_id}).\n"
              f"# Apply: ikpipe preset {out} | xargs -d '\\n' dvc exp run   (or ikpipe train --params {out})\n")
    write_text_atomic(out, header + yaml.safe_dump(best_params(doc, family, robot, best["values"]),
                                                   sort_keys=False, default_flow_style=None),
                      "sweep result")
    return best


def _tune(payload: dict, space: dict, trials: int, grid: bool, asha: bool, max_concurrent: int | None,
          cpus_per_trial: int, seed: int, lines) -> None:
    """Run the trials on Ray Tune: Optuna's TPE (seeded) or the grid, ASHA on the per-epoch metric.

    SIGTERM or SIGHUP ends it with :class:`~ikpipe.interrupts.Interrupted`: Ray discards the exception of
    a signal handled while it waits (inside its C++ code), so Tune's loop also raises a recorded signal
    again at each of its steps (a stopper), and never goes on with the sweep."""
    import optuna
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler
    from ray.tune.search.optuna import OptunaSearch

    objective = payload["objective"]
    class FinalValues(OptunaSearch):
        """Optuna told each trial's final objective only: an epoch's report holds the per-epoch metric
        for ASHA and None for the objective, so a trial ASHA stops ends PRUNED in Optuna's study."""

        def on_trial_result(self, trial_id: str, result: dict) -> None:
            pass

    class RaiseInterrupt(tune.stopper.Stopper):
        """Raises a signal recorded but discarded inside Ray (see above) at Tune's next step."""

        def __call__(self, trial_id: str, result: dict) -> bool:
            return False

        def stop_all(self) -> bool:
            raise_if_interrupted()
            return False

    search = None if grid else FinalValues(metric=objective, mode="min", seed=seed)
    scheduler = None
    if asha:
        swept = space.get("epochs", payload["hyper"].get("epochs") or 1)
        epochs = int(max(swept.candidates()) if isinstance(swept, Dimension) else swept)
        # max_t above the longest fit (an epoch's report each, epoch 0 included, then the final one):
        # ASHA stops only at its rungs, never a trial that is still within its epochs
        scheduler = ASHAScheduler(metric=EPOCH_METRIC, mode="min", time_attr="training_iteration",
                                  max_t=epochs + 3, grace_period=max(1, epochs // 10), reduction_factor=3)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    # reuse_actors: a trial's worker process (ikpipe, torch and MLflow imported) serves the next trial;
    # not after an ASHA stop, which leaves the trial's thread inside its fit
    trainable = tune.with_resources(tune.with_parameters(_trial, payload=payload), {"cpu": cpus_per_trial})
    # Tune's own tables would go to stdout: the lines of ``lines`` and MLflow hold what a sweep shows;
    # Tune's working files live in a temporary folder
    # Tune's own Ctrl-C handler would end the sweep as if it had finished: ikpipe's (exit 130) applies
    quiet = {"RAY_AIR_NEW_OUTPUT": "0", "TUNE_DISABLE_SIGINT_HANDLER": "1"}
    with tempfile.TemporaryDirectory(prefix="ikpipe-sweep-") as storage, patch.dict(os.environ, quiet):
        tuner = tune.Tuner(
            trainable, param_space=tune_space(space),
            tune_config=tune.TuneConfig(num_samples=1 if grid else trials, search_alg=search, scheduler=scheduler,
                                        max_concurrent_trials=max_concurrent, reuse_actors=not asha),
            run_config=tune.RunConfig(storage_path=storage, name="sweep", verbose=0, callbacks=[lines],
                                      log_to_file=True, stop=RaiseInterrupt()))
        tuner.fit()
