"""The structure the code is held to: DVC deps mirror what each stage loads, and the imports run one way.

1. Each stage of dvc.yaml (every ``foreach``/``matrix`` item) runs one ``ikpipe`` command. The modules
   it loads are those a fresh interpreter holds after importing ``ikpipe.cli`` and every ikpipe module
   imported *inside a function* on the command's code path (found in the source: the functions the
   command's function refers to, transitively; an ``if family == "..."`` branch the stage's family
   does not take is skipped), plus the robot files it reads (its robot argument and, when it builds
   the eval trajectories, their teleop master). Every one must be covered by a dep of the stage, and
   every ikpipe file a dep covers must be loaded: touching a module makes exactly the stages that
   load it stale.
2. The import graph among ikpipe modules (module level and inside functions): the library never
   imports a stage, the CLI, MLflow or its module; models never import export; no cycles.
"""

from __future__ import annotations

import ast
import functools
import itertools
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from conftest import REPO, ROOT, import_edges, imported_modules, module_files, resolve_from

MODULES = module_files()
ROBOT_FILES = sorted(p.relative_to(REPO).as_posix() for pattern in ("*.yaml", "*.urdf")
                     for p in (ROOT / "robots").glob(pattern))
TRACKED = sorted([p.relative_to(REPO).as_posix() for p in MODULES.values()] + ROBOT_FILES)
"""Every file under ikpipe/ a stage may load: the modules and the robot files."""

OVER_APPROXIMATED = {
    ("eval@planar3r-*", "ikpipe/robots/wam7.yaml"): "the teleop master of the eval trajectories",
    ("eval-dls@planar3r", "ikpipe/robots/wam7.yaml"): "the teleop master of the eval trajectories",
    ("sim@planar3r-*", "ikpipe/robots/wam7.yaml"): "the teleop master of the eval trajectories",
    ("sample@planar3r", "ikpipe/robots/wam7.yaml"): "the teleop master of titan2's region",
}
"""(stage pattern, file) listed as a dep though that item never reads it. The eval trajectories
(eval params, one section for every robot) give titan2 a WAM-driven teleop path, and its region is
declared by the WAM's workspace; a DVC foreach or matrix cannot list a file for some of its items
only, so every eval, sim and sample stage depends on the master's file."""


# -- the stages of dvc.yaml, every foreach/matrix item expanded ----------------------------------

def _lookup(context: dict, dotted: str):
    value = context
    for part in dotted.strip().split("."):
        value = value[part]
    return value


def _substitute(value, context: dict):
    """``value`` with every ``${a.b}`` replaced (a whole-string ``${x}`` keeps x's type)."""
    if isinstance(value, str):
        whole = re.fullmatch(r"\$\{([^}]+)\}", value)
        if whole:
            return _lookup(context, whole.group(1))
        return re.sub(r"\$\{([^}]+)\}", lambda m: str(_lookup(context, m.group(1))), value)
    if isinstance(value, list):
        return [_substitute(v, context) for v in value]
    if isinstance(value, dict):
        return {_substitute(k, context): _substitute(v, context) for k, v in value.items()}
    return value


URDF_PROBE = {"urdf_probe": {"urdf": "ikpipe/robots/wam7.urdf", "base": "base_link", "tip": "tool",
                              "task": "x,y,z,wx,wy,wz", "length_unit": "m"}}
"""A URDF robot declared as params.yaml's ``urdf_robots`` would declare one (the study declares none), so
that the robot stage is checked too."""


@functools.cache
def stages() -> dict[str, dict]:
    """Every stage of dvc.yaml, named as DVC names them (``train@planar3r-mlp``): name → definition."""
    doc = yaml.safe_load((REPO / "dvc.yaml").read_text(encoding="utf-8"))
    params = yaml.safe_load((REPO / "params.yaml").read_text(encoding="utf-8"))
    params["urdf_robots"] = {**URDF_PROBE, **(params.get("urdf_robots") or {})}
    out = {}
    for name, stage in doc["stages"].items():
        if "foreach" in stage:
            items = _substitute(stage["foreach"], params)
            pairs = items.items() if isinstance(items, dict) else enumerate(items)
            for key, item in pairs:
                out[f"{name}@{key}"] = _substitute(stage["do"], {**params, "key": key, "item": item})
        elif "matrix" in stage:
            axes = {axis: _substitute(values, params) for axis, values in stage["matrix"].items()}
            body = {k: v for k, v in stage.items() if k != "matrix"}
            for combo in itertools.product(*axes.values()):
                item = dict(zip(axes, combo))
                out[f"{name}@{'-'.join(map(str, combo))}"] = _substitute(body, {**params, "item": item})
        else:
            out[name] = _substitute(stage, params)
    return out


def dep_paths(stage: dict) -> list[str]:
    return [d if isinstance(d, str) else next(iter(d)) for d in stage.get("deps", [])]


def covers(dep: str, path: str) -> bool:
    """A dep that is a file equals ``path``; a dep that is a folder contains it."""
    dep = dep.rstrip("/")
    return path == dep or path.startswith(f"{dep}/")


# -- the CLI's commands -------------------------------------------------------------------------

@functools.cache
def cli_commands() -> dict[str, tuple[str, list[str]]]:
    """``ikpipe`` command → (its function in ikpipe/cli.py, the names of its positional arguments),
    read from the click command typer builds (so aliases of argument types count)."""
    import typer.main

    from ikpipe.cli import app

    group = typer.main.get_command(app)
    return {name: (cmd.callback.__name__, [p.name for p in cmd.params if p.param_type_name == "argument"])
            for name, cmd in group.commands.items()}


def parse_cmd(cmd: str) -> tuple[str, dict[str, str], dict[str, str]]:
    """A stage's cmd → (command, positional arguments by name, options)."""
    tokens = shlex.split(cmd)
    assert tokens[0] == "ikpipe", f"cmd {cmd!r} does not run the ikpipe CLI"
    command = tokens[1]
    assert command in cli_commands(), f"cmd {cmd!r}: no `ikpipe {command}` command in ikpipe/cli.py"
    names = cli_commands()[command][1]
    values = tokens[2:2 + len(names)]
    assert not any(v.startswith("-") for v in values), f"cmd {cmd!r}: expected {names} first"
    rest = tokens[2 + len(names):]
    options = {rest[i]: rest[i + 1] if i + 1 < len(rest) and not rest[i + 1].startswith("--") else ""
               for i in range(len(rest)) if rest[i].startswith("--")}
    return command, dict(zip(names, values)), options


# -- the code path of a command: functions reached by name, and the imports inside them ---------

class Source:
    """One module's top-level functions, classes and assigned names ("units": a registry such as
    ``EXPORTERS = {"c": _c, ...}`` reaches what it maps to) and its module-level import bindings."""

    def __init__(self, name: str, path: Path):
        self.name, self.path = name, path
        tree = ast.parse(path.read_text(encoding="utf-8"))
        self.units: dict[str, ast.AST] = {node.name: node for node in tree.body if isinstance(
            node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))}
        for node in tree.body:
            if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
                self.units.setdefault(node.targets[0].id, node)
        self.bindings: dict[str, tuple[str, str | None]] = {}
        for node in _imports_outside_defs(tree):
            self.bindings.update(bindings(path, node))


def _imports_outside_defs(tree) -> list:
    """The import statements run at import time (not inside a function or class)."""
    out = []

    def visit(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                continue
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                out.append(child)
            visit(child)
    visit(tree)
    return out


def bindings(path: Path, node) -> dict[str, tuple[str, str | None]]:
    """Names an import statement binds: name → (module, attribute or None)."""
    if isinstance(node, ast.Import):
        return {(a.asname or a.name.split(".")[0]): (a.name if a.asname else a.name.split(".")[0], None)
                for a in node.names}
    module = resolve_from(path, node)
    return {(a.asname or a.name): (module, a.name) for a in node.names if a.name != "*"}


@functools.cache
def sources() -> dict[str, Source]:
    return {name: Source(name, path) for name, path in MODULES.items()}


def _target(binding, seen=()):
    module, attr = binding
    if attr is None:
        return ("module", module) if module in MODULES else None
    if f"{module}.{attr}" in MODULES:
        return ("module", f"{module}.{attr}")
    return resolve(module, attr, seen) if module in MODULES else None


def resolve(module: str, name: str, seen=()):
    """What ``name`` is in ``module``: ("unit", module, name) for its function or class (following
    re-exports), ("module", m) for a module, None for anything else."""
    if (module, name) in seen:
        return None
    src = sources()[module]
    if name in src.units:
        return ("unit", module, name)
    if name in src.bindings:
        return _target(src.bindings[name], (*seen, (module, name)))
    return None


def _branch(test, family):
    """True/False when ``test`` is ``family == "x"`` / ``family != "x"`` with ``family`` known."""
    if (family is not None and isinstance(test, ast.Compare) and isinstance(test.left, ast.Name)
            and test.left.id == "family" and len(test.ops) == 1 and isinstance(test.comparators[0], ast.Constant)
            and isinstance(test.ops[0], (ast.Eq, ast.NotEq))):
        equal = family == test.comparators[0].value
        return equal if isinstance(test.ops[0], ast.Eq) else not equal
    return None


def _walk_taken(node, family):
    """``ast.walk`` that skips the branch of ``if family == ...`` the family does not take."""
    yield node
    if isinstance(node, ast.If):
        taken = _branch(node.test, family)
        if taken is not None:
            for child in node.body if taken else node.orelse:
                yield from _walk_taken(child, family)
            return
    for child in ast.iter_child_nodes(node):
        yield from _walk_taken(child, family)


@functools.cache
def code_path(command_function: str, family: str | None) -> tuple[frozenset, frozenset]:
    """From ``ikpipe.cli.<command_function>``: (the units reached by name, the ikpipe modules imported
    inside them)."""
    reached, lazy = set(), set()
    queue = [("ikpipe.cli", command_function)]
    while queue:
        module, unit = queue.pop()
        if (module, unit) in reached:
            continue
        reached.add((module, unit))
        node = sources()[module].units[unit]
        local = {}
        for imp in ast.walk(node):
            if isinstance(imp, (ast.Import, ast.ImportFrom)):
                found = bindings(MODULES[module], imp)
                local.update(found)
                for target_module, attr in found.values():
                    if target_module in MODULES:
                        lazy.add(target_module)
                    if attr and f"{target_module}.{attr}" in MODULES:
                        lazy.add(f"{target_module}.{attr}")
        args = node.args if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) else None
        knows_family = args is not None and "family" in [a.arg for a in (*args.args, *args.kwonlyargs)]

        def lookup(name):
            return _target(local[name]) if name in local else resolve(module, name)

        for ref in _walk_taken(node, family if knows_family else None):
            hit = None
            if isinstance(ref, ast.Name):
                hit = lookup(ref.id)
            elif isinstance(ref, ast.Attribute) and isinstance(ref.value, ast.Name):
                base = lookup(ref.value.id)
                if base and base[0] == "module":
                    hit = resolve(base[1], ref.attr)
            if hit and hit[0] == "unit":
                queue.append(hit[1:])
    return frozenset(reached), frozenset(lazy)


# -- what a stage loads, in a fresh interpreter --------------------------------------------------

_PROBE = """
import importlib, json, sys
import ikpipe.cli
from ikpipe.kinematics import Robot, load_robot
read = []
_parse = Robot.from_yaml_text.__func__
Robot.from_yaml_text = classmethod(lambda cls, text, source="<robot file>": (read.append(source), _parse(cls, text, source))[1])
lazy, robot, trajectories_from, region_from = json.loads(sys.argv[1])
for name in lazy:
    importlib.import_module(name)
modules = {m: getattr(sys.modules[m], "__file__", None) for m in sys.modules if m.split(".")[0] == "ikpipe"}
if robot is not None:
    arm = load_robot(robot)
    if trajectories_from is not None:   # the stage builds the eval trajectories: their robot files
        from ikpipe.evaluation.trajectories import build_all
        from ikpipe.params import eval_settings, read_params
        build_all(arm, eval_settings(read_params(trajectories_from)))
    if region_from is not None:         # the stage declares its region from params: its robot files
        from pathlib import Path
        from ikpipe.params import sample_region
        from ikpipe.region import region_from_spec
        spec, where = sample_region(Path(region_from), arm.name, None)
        if spec is not None:
            region_from_spec(arm, spec, where)
print(json.dumps({"modules": modules, "robot_sources": read}))
"""


@functools.cache
def _probe(lazy: tuple, robot: str | None, trajectories_from: str | None, region_from: str | None) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", _PROBE, json.dumps([list(lazy), robot, trajectories_from, region_from])],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@functools.cache
def load_set(stage_name: str) -> dict[str, str]:
    """Every file under ikpipe/ the stage loads: repo-relative path → the module (or robot) it is."""
    command, arguments, options = parse_cmd(stages()[stage_name]["cmd"])
    function = cli_commands()[command][0]
    reached, lazy = code_path(function, arguments.get("family"))
    builds_trajectories = any(("ikpipe.evaluation.trajectories", name) in reached for name in ("build_all", "build"))
    declares_region = ("ikpipe.params", "sample_region") in reached
    params = options.get("--params", "params.yaml")
    probe = _probe(tuple(sorted(lazy)), arguments.get("robot"), params if builds_trajectories else None,
                   params if declares_region else None)
    out = {}
    for module, file in probe["modules"].items():
        if file is not None:
            out[Path(file).resolve().relative_to(REPO).as_posix()] = module
    for source in probe["robot_sources"]:
        source = source.removeprefix("URDF ")          # load_robot's source name of a URDF chain
        bundled = ROOT / "robots" / source
        path = bundled if bundled.is_file() else REPO / source
        out[path.resolve().relative_to(REPO).as_posix()] = f"robot file {source}"
    return out


def _over_approximated(stage_name: str, path: str) -> bool:
    return any(re.fullmatch(pattern.replace("*", ".*"), stage_name) and file == path
               for pattern, file in OVER_APPROXIMATED)


# -- 1. deps mirror what each stage loads --------------------------------------------------------

@pytest.mark.parametrize("stage_name", sorted(stages()))
def test_the_deps_cover_every_module_the_stage_loads(stage_name):
    deps = dep_paths(stages()[stage_name])
    missing = [f"{what} ({path})" for path, what in sorted(load_set(stage_name).items())
               if not any(covers(dep, path) for dep in deps)]
    assert not missing, f"stage {stage_name} loads {', '.join(missing)} but no dep in dvc.yaml covers it"


def test_touching_a_module_makes_exactly_the_stages_that_load_it_stale():
    problems = []
    for path in TRACKED:
        listed = {s for s, stage in stages().items() if any(covers(dep, path) for dep in dep_paths(stage))}
        loaded = {s for s in stages() if path in load_set(s)}
        stale_not_loaded = sorted(s for s in listed - loaded if not _over_approximated(s, path))
        loaded_not_listed = sorted(loaded - listed)
        if stale_not_loaded:
            problems.append(f"{path}: stale but not loaded in {', '.join(stale_not_loaded)}")
        if loaded_not_listed:
            problems.append(f"{path}: loaded but not listed in {', '.join(loaded_not_listed)}")
    assert not problems, "\n".join(problems)


def test_the_known_over_approximations_still_are_ones():
    for (pattern, path), why in OVER_APPROXIMATED.items():
        matching = [s for s in stages() if re.fullmatch(pattern.replace("*", ".*"), s)]
        assert matching, f"no stage matches {pattern} ({why})"
        for stage_name in matching:
            assert any(covers(dep, path) for dep in dep_paths(stages()[stage_name])), \
                f"{stage_name} no longer lists {path}: drop it from OVER_APPROXIMATED"
            assert path not in load_set(stage_name), \
                f"{stage_name} loads {path} now: drop it from OVER_APPROXIMATED"


def test_every_stage_runs_the_cli_and_names_its_stage_module():
    for name, stage in stages().items():
        command, _, _ = parse_cmd(stage["cmd"])
        stage_modules = {m for m in MODULES if m.startswith("ikpipe.stages.")}
        loaded = {module for module in load_set(name).values()}
        assert "ikpipe.cli" in loaded, name
        assert loaded & stage_modules, f"stage {name} (`ikpipe {command}`) loads no ikpipe.stages module"


# -- 2. the import graph -------------------------------------------------------------------------

LIBRARY = ["kinematics", "region.py", "sampling.py", "dataset.py", "settings.py", "models", "fitting.py", "evaluation", "export", "sim", "fileio",
           "errors.py", "search_space.py", "params.py"]
ABOVE_THE_LIBRARY = ("ikpipe.stages", "ikpipe.cli", "ikpipe.commandline", "ikpipe.mlflow_runs", "mlflow")
ABOVE_THE_CORE = ("ikpipe.params",)
"""Only the stages read the parameters: the library below params never imports it."""


def _files(part: str) -> list[Path]:
    return [ROOT / part] if part.endswith(".py") else sorted((ROOT / part).rglob("*.py"))


def _matching(names, prefixes) -> list[str]:
    return sorted(n for n in names if any(n == p or n.startswith(f"{p}.") for p in prefixes))


@pytest.mark.parametrize("part", LIBRARY)
def test_the_library_imports_nothing_above_it(part):
    above = ABOVE_THE_LIBRARY if part == "params.py" else ABOVE_THE_LIBRARY + ABOVE_THE_CORE
    for path in _files(part):
        bad = _matching(imported_modules(path), above)
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_no_model_imports_export():
    for path in _files("models"):
        bad = _matching(imported_modules(path), ("ikpipe.export",))
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}: models must not know their exporters"


def import_graph() -> dict[str, set[str]]:
    return {name: import_edges(path, MODULES) - {name} for name, path in MODULES.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as [a, b, ..., a], or None."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_the_import_graph_has_no_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, f"import cycle: {' -> '.join(cycle)}"


def test_the_cycle_check_sees_a_submodule_importing_its_package():
    graph = {"p": {"p.a"}, "p.a": {"p"}}       # p/__init__ imports a, a imports p's names
    assert find_cycle(graph) == ["p", "p.a", "p"]
    assert find_cycle({"p": {"p.a", "p.b"}, "p.a": {"p.b"}, "p.b": set()}) is None


# -- 3. sizes a reader can hold ----------------------------------------------------------------

MAX_MODULE_LINES, MAX_FUNCTION_LINES = 500, 80


def test_no_module_over_500_lines_and_no_function_over_80():
    too_long = []
    for path in sorted(ROOT.rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        if len(text.splitlines()) > MAX_MODULE_LINES:
            too_long.append(f"{path.relative_to(REPO)}: {len(text.splitlines())} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    too_long.append(f"{path.relative_to(REPO)}: {node.name} is {length} lines")
    assert not too_long, "split these: " + "; ".join(too_long)
