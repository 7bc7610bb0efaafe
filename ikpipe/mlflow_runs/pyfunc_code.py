"""An ikpipe model folder as an MLflow pyfunc, logged as code (MLflow's "models from code"): MLflow runs
this file when the model is logged and when it is loaded; nothing is pickled."""

import mlflow.models

from ikpipe.mlflow_runs import pyfunc_model

mlflow.models.set_model(pyfunc_model())
