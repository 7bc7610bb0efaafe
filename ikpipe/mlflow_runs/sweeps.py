"""Sweep runs: one parent run per sweep, a child run per trial (:mod:`ikpipe.stages.sweep`)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager

from .experiments import robot_experiment
from .runs import MAX_PARAM_CHARS, ModelRun, end_run, log_params, log_process, run_tags
from .store import store_client, tracking_uri


class SweepRun(ModelRun):
    """The parent run of a sweep (:func:`start_sweep_run`)."""

    def log_sweep_result(self, objective: str, score: float, values: dict, best_run_id: str,
                         outcomes: dict) -> None:
        """Log the best trial (its ``objective`` ``score``, ``values``, run id), the trial counts and
        every trial's outcome (``outcomes``, as ``sweep/trials.json``), and the run's description."""
        statuses = [o.get("status") for o in outcomes.values()]
        stopped = sum(1 for o in outcomes.values() if o.get("score") is None and o.get("status") == "FINISHED")
        self.log_metrics({f"best_{objective}": score, "trials_finished": statuses.count("FINISHED") - stopped,
                          "trials_stopped_early": stopped, "trials_failed": statuses.count("FAILED")})
        self.client.set_tag(self.run_id, "ikpipe.sweep.best_run_id", best_run_id)
        self.client.set_tag(self.run_id, "ikpipe.sweep.best", json.dumps(values)[:MAX_PARAM_CHARS])
        self.log_json(outcomes, "sweep/trials.json")
        self.describe(f"sweep of {len(outcomes)} trials: best {objective} {score:.4g} with {json.dumps(values)} "
                      f"(run {best_run_id})")


@contextmanager
def start_sweep_run(robot: str, family: str, settings: dict, tags: dict | None = None,
                    details: dict | None = None) -> Iterator[SweepRun]:
    """Create the parent run of a sweep of ``family`` on ``robot`` (experiment ``robot``, run name
    ``<robot>-<family>-sweep``, tag ``ikpipe.kind`` = sweep and ``tags``; ``settings`` logged as params,
    ``details`` in its process record) and yield it. It ends FINISHED, KILLED on an interrupt, FAILED otherwise (with the reason as the tag
    ``ikpipe.ended``)."""
    uri = tracking_uri()
    client = store_client(uri)
    exp_id = robot_experiment(client, robot, uri)
    run_id = client.create_run(exp_id, tags=run_tags(robot, family, {"ikpipe.kind": "sweep", **(tags or {})}),
                               run_name=f"{robot}-{family}-sweep").info.run_id
    try:
        log_process(client, run_id, details)
        log_params(client, run_id, settings)
        yield SweepRun(client, run_id, {"run_id": run_id, "experiment_id": exp_id, "experiment": robot,
                                        "family": family, "robot": robot})
        client.set_terminated(run_id, status="FINISHED")
    except BaseException as exc:
        end_run(client, run_id, exc)
        raise


@contextmanager
def start_trial_run(uri: str, parent: dict, name: str, params: dict) -> Iterator[ModelRun]:
    """Create a sweep trial's run, a child (tag ``mlflow.parentRunId``) of the sweep run ``parent``
    (:attr:`SweepRun.record`) in the store ``uri`` (given: a Ray worker's folder and environment are
    not the driver's), log ``params`` and yield it. It ends FINISHED, or KILLED / FAILED with the
    reason (tag ``ikpipe.ended``) when the block raises."""
    client = store_client(uri)
    tags = {"mlflow.parentRunId": parent["run_id"], "ikpipe.kind": "sweep-trial", "robot": parent["robot"],
            "family": parent["family"]}
    run_id = client.create_run(parent["experiment_id"], tags=tags, run_name=name).info.run_id
    try:
        log_process(client, run_id)   # the worker's pid and host
        log_params(client, run_id, params)
        yield ModelRun(client, run_id)
        client.set_terminated(run_id, status="FINISHED")
    except BaseException as exc:
        end_run(client, run_id, exc)
        raise


def close_trial_runs(uri: str, parent_id: str, outcomes: dict[str, tuple[str, str]],
                     lost: tuple[str, str] = ("FAILED", "its trial ended without a result (worker lost)")) -> list[str]:
    """End the child runs of sweep run ``parent_id`` left RUNNING: a trial stopped early by the
    scheduler (its worker stopped inside the fit), lost with its worker, or stopped by an interrupt of
    the sweep. ``outcomes`` maps a run id to (status, reason) as the sweep saw the trial; a run not in
    it ends with ``lost`` (status, reason); the reason is also the run's description (its
``mlflow.note.content``) where the trial left none. Returns the run ids ended here."""
    client = store_client(uri)
    run = client.get_run(parent_id)
    found = client.search_runs([run.info.experiment_id], max_results=10_000, filter_string=(
        f"tags.mlflow.parentRunId = '{parent_id}' and attributes.status = 'RUNNING'"))
    for child in found:
        status, reason = outcomes.get(child.info.run_id, lost)
        client.set_tag(child.info.run_id, "ikpipe.ended", reason or status.lower())
        if reason and "mlflow.note.content" not in child.data.tags:
            # a trial its worker did not live to describe (stopped by Tune before its own note) says why here
            client.set_tag(child.info.run_id, "mlflow.note.content", reason)
        client.set_terminated(child.info.run_id, status=status)
    return [child.info.run_id for child in found]
