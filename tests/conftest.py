"""Shared helpers of the tests: the study's trajectory definitions (params.yaml), and for the
architecture tests the ikpipe modules, their files and the imports they state (read from the source,
not executed)."""

from __future__ import annotations

import ast
import atexit
import copy
import os
import shutil
import tempfile
from pathlib import Path

import yaml

import ikpipe

if os.environ.get("PYTEST_XDIST_WORKER"):
    # Each pytest-xdist worker's processes get a temporary folder of their own, as one pytest process's
    # do: an ikpipe process removes the leftovers of gone ikpipe processes in its temporary folder and
    # says so, which a test of another worker must not see in its output.
    os.environ["TMPDIR"] = tempfile.mkdtemp(prefix=f"ikpipe-tests-{os.environ['PYTEST_XDIST_WORKER']}-")
    tempfile.tempdir = None
    atexit.register(shutil.rmtree, os.environ["TMPDIR"], True)

ROOT = Path(ikpipe.__file__).parent
"""The ikpipe package folder."""

REPO = ROOT.parent
"""The repository (dvc.yaml, params.yaml)."""

STUDY_TRAJECTORIES: dict = yaml.safe_load((REPO / "params.yaml").read_text(encoding="utf-8"))["eval"]["trajectories"]
"""params.yaml's ``eval.trajectories``: robot → trajectory name → definition (read, not to be modified)."""


def trajectories(over: dict) -> dict:
    """:data:`STUDY_TRAJECTORIES` with ``over`` merged in key by key, e.g.
    ``{"planar3r": {"circle": {"duration": 1.0}, "rectangle": None}}`` shortens the circle and
    drops the rectangle (a null trajectory is not built)."""
    out = copy.deepcopy(STUDY_TRAJECTORIES)
    for robot, per_name in over.items():
        for name, spec in per_name.items():
            out[robot][name] = None if spec is None else {**out[robot][name], **spec}
    return out


def module_name(path: Path) -> str:
    """``ikpipe/models/rbf.py`` → ``ikpipe.models.rbf``; a package's ``__init__.py`` → the package."""
    parts = ("ikpipe", *Path(path).relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def module_files() -> dict[str, Path]:
    """Every ikpipe module: name → file."""
    return {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _package(path: Path) -> str:
    """The package relative imports in ``path`` start from."""
    name = module_name(path)
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def resolve_from(path: Path, node: ast.ImportFrom) -> str:
    """The absolute module name of ``from <node> import ...`` written in ``path``."""
    if not node.level:
        return node.module
    base = _package(path).split(".")
    base = base[: len(base) - node.level + 1]
    return ".".join([*base, *([node.module] if node.module else [])])


def imported_modules(path: Path) -> set[str]:
    """Absolute names of every module ``path`` imports (relative imports resolved), at any depth
    (module level and inside functions); ``from X import a`` gives both X and X.a."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            module = resolve_from(path, node)
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)
    return names


def import_edges(path: Path, modules) -> set[str]:
    """The ikpipe modules (names in ``modules``) that ``path`` imports, at any depth: ``import X`` and
    ``from X import name`` give X, ``from X import sub`` gives the submodule X.sub when it is one
    (so ``from . import x`` in a package is an import of its submodule x, not of the package)."""
    edges = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            edges.update(alias.name for alias in node.names if alias.name in modules)
        elif isinstance(node, ast.ImportFrom):
            module = resolve_from(path, node)
            for alias in node.names:
                if f"{module}.{alias.name}" in modules:
                    edges.add(f"{module}.{alias.name}")
                elif module in modules:
                    edges.add(module)
    return edges


def process_record(client, run_id: str, folder: Path) -> dict:
    """The ``ikpipe/process.json`` artifact of ``run_id`` (pid, host, versions, inputs), downloaded into
    ``folder`` through ``client`` (an SQLite store's artifacts read without a server)."""
    import json

    from ikpipe.mlflow_runs import serve_artifacts_locally

    serve_artifacts_locally()
    folder.mkdir(parents=True, exist_ok=True)
    return json.loads(Path(client.download_artifacts(run_id, "ikpipe/process.json", str(folder))).read_text())
