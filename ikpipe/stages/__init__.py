"""The pipeline's stages, one module per ``ikpipe`` command: each reads its parameters
(:mod:`ikpipe.params`), opens its inputs (:mod:`.inputs` checks they were made for the
robot and family at hand), calls the library (dataset, models, evaluation, export),
writes its outputs and logs to MLflow (:mod:`ikpipe.mlflow_runs`).

The library never imports this package; the CLI only parses options, shows progress and
calls a stage.
"""

import sys


def to_stderr(text: str) -> None:
    """Default ``progress`` of the stages: one line on stderr (stdout stays clean for pipes)."""
    print(text, file=sys.stderr)
