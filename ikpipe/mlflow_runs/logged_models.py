"""What an MLflow Model of ikpipe's is: its name, signature, metadata and page parameters, and the pyfunc
(logged as code) that loads an ikpipe model folder; :meth:`.runs.ModelRun.log_model` logs it."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def signature(robot, dtype):
    """q (N, dof) → J† (N, dof·task_dim), both of ``dtype``."""
    from mlflow.models import ModelSignature
    from mlflow.types import Schema, TensorSpec

    dtype = np.dtype(dtype)
    return ModelSignature(inputs=Schema([TensorSpec(dtype, (-1, robot.dof))]),
                          outputs=Schema([TensorSpec(dtype, (-1, robot.label_dim))]))


def model_name(robot: str, family: str) -> str:
    """The name of a family's logged MLflow Model: ``<robot>-<family>`` (its ONNX export adds ``-onnx``)."""
    return f"{robot}-{family}"


def model_params(robot, family: str, region, dtype) -> dict[str, str]:
    """A logged model's parameters, what its page shows: robot, family, kinematics hash, length unit,
    the working region in words and the input and output layout in ``dtype``."""
    from ..region import describe

    dtype = np.dtype(dtype).name
    return {**_identity(robot, family),
            "region": "the whole joint box" if region is None else describe(region, robot),
            "input": f"q (N, {robot.dof}) {dtype}: joint positions (rad, or {robot.length_unit} for prismatic)",
            "output": f"J+ (N, {robot.label_dim}) {dtype}: {_layout(robot)}"}


def model_metadata(robot, family: str, region) -> dict:
    """An MLflow Model's metadata: robot, kinematics identity, length unit, family, working region, layout."""
    return {**_identity(robot, family), "working_region": None if region is None else region.to_dict(),
            "output": f"J+ (N, {robot.label_dim}): {_layout(robot)}"}


def _identity(robot, family: str) -> dict[str, str]:
    return {"robot": robot.name, "family": family, "kinematics_hash": robot.kinematics_hash,
            "length_unit": robot.length_unit}


def _layout(robot) -> str:
    return f"row n is J+(q[n]) of shape ({robot.dof}, {robot.task_dim}) flattened row-major"


PYFUNC_CODE = Path(__file__).with_name("pyfunc_code.py")
"""The model code of :meth:`ModelRun.log_model` (MLflow "models from code": nothing is pickled); a
file of the package, so that the logged model names where its code came from, not a temporary file."""


def pyfunc_model():
    """An ``mlflow.pyfunc.PythonModel`` over an ikpipe model folder (the artifact ``model``:
    ``model.json`` + ``arrays.npz``): ``load_context`` loads it with :func:`ikpipe.models.load_model`;
    ``predict(q (N, dof))`` returns ``Model.predict(q)``, J† as (N, dof·task_dim) float64."""
    from mlflow.pyfunc import PythonModel

    from ..models import load_model

    class JacobianPinv(PythonModel):
        def load_context(self, context):
            self.model = load_model(context.artifacts["model"])

        # an ndarray hint: MLflow checks q against the signature's tensor spec, not against the hint
        def predict(self, context, model_input: np.ndarray, params=None) -> np.ndarray:
            return self.model.predict(np.asarray(model_input, dtype=np.float64))

    return JacobianPinv()
