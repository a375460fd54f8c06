"""Every backticked dotted name in the code, docs and configs points at something that exists.

A name such as `learning.qlearning.train_chunks`, `GridLevel.neighbors`, `agent.gamma` or
`multires_q.FunctionPlant` is resolved against the tree as it is now: the package's modules (by
full path, by subpackage or by a module's own name), the classes and functions they define
(with their attributes, dataclass and named-tuple fields), the settings (`Config`'s dataclass
tree), the modules of `experiments/` and `tests/` (parsed, not imported: by file, the names
they define and their classes' attributes), and the keys of a run's summary
(`tests/golden/default_run.json`). A name whose first part is none of these must start with one
of the `OTHER_NAMESPACES` below (other projects' modules, Hydra's own settings) or be one of
the `NOT_TREE_NAMES`; file names are skipped. So a module that was renamed or moved, and every
mention of it left behind, fails here with the file, the line and the name.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import json
import pkgutil
import re
from functools import cache
from pathlib import Path

import pytest

import multires_q

ROOT = Path(__file__).resolve().parents[1]
# Where names are written for readers: the package, experiments, tests, configs and docs. The
# changelog is history: it names what things were called then.
SOURCES = (["README.md"] + sorted(f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md"))
           + ["multires_q", "experiments", "tests", "configs", "notebooks"])
NAME = re.compile(r"`([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+)(?:\([^`]*\))?`")
FILE_SUFFIXES = {"json", "md", "csv", "png", "npz", "py", "toml", "yaml", "yml", "log", "txt",
                 "ipynb", "jsonl", "typed", "cff", "cfg", "pdf", "svg", "html", "ckpt", "pkl",
                 "tsv", "lock"}
# First parts that are not this project's: other libraries (checked by their own projects),
# Hydra's own settings (`hydra.launcher.*`), the `cfg` / `summary` variables of examples, and
# the attribute `.at` of JAX arrays.
OTHER_NAMESPACES = {"jax", "jnp", "lax", "np", "numpy", "os", "sys", "hydra", "omegaconf",
                    "gymnax", "gymnasium", "neuralfoil", "optax", "chex", "scipy", "matplotlib",
                    "plt", "pytest", "submitit", "mlflow", "tensorboard", "tqdm", "xfoil",
                    "pathlib", "functools", "dataclasses", "typing", "math", "time", "signal",
                    "subprocess", "multiprocessing", "concurrent", "threading", "logging",
                    "json", "nbclient", "ipykernel", "aerosandbox", "rlax", "cProfile", "cfg",
                    "summary", "self", "mypackage"}
# Names that are not of the tree and cannot be told from one by their first part: keys of
# summaries the pinned default run does not write, MLflow tags, and attributes of a variable
# of the example or function around them.
NOT_TREE_NAMES = {
    "timings_s.total": "summary.json key (timings are not pinned)",
    "sequence.success": "summary.json key of a goal-sequence run",
    "sequence.agent_success": "summary.json key of a goal-sequence run",
    "multiresolution.fraction_of_single": "summary.json key written beside the baseline",
    "single_resolution.skipped": "summary.json key of a run whose baseline was skipped",
    "multires_q.run_key": "MLflow tag", "multires_q.logged": "MLflow tag",
    "success.mean": "a variable's method", "out.q": "a variable's field",
    "carry.next_bits": "a variable's field", "job._interrupt": "a variable's method",
    "table.plant_points": "a variable's field", "env.reset": "a gymnax environment's method",
    "env.step": "a gymnax environment's method",
    "actor.apply": "a flax network's method", "toy.box_level": "the toy fixture's builder",
    "toy.chain_level": "the toy fixture's builder",
    "Environment.step": "gymnax.environments.environment.Environment's method",
    "Environment.reset": "gymnax.environments.environment.Environment's method",
}


def source_files() -> list[Path]:
    files = []
    for entry in SOURCES:
        path = ROOT / entry
        if path.is_file():
            files.append(path)
        else:
            files += sorted(p for p in path.rglob("*")
                            if p.suffix in {".py", ".md", ".yaml", ".ipynb"}
                            and "__pycache__" not in p.parts
                            and ".ipynb_checkpoints" not in p.parts)
    return files


@cache
def package_modules() -> dict[str, list[str]]:
    """Every module of the package under each name it is called by: full dotted path, the
    path below `multires_q`, and the module's own name (which may be shared)."""
    names: dict[str, list[str]] = {}
    for info in pkgutil.walk_packages(multires_q.__path__, "multires_q."):
        full = info.name
        for key in (full, full.removeprefix("multires_q."), full.rpartition(".")[2]):
            names.setdefault(key, []).append(full)
    names["multires_q"] = ["multires_q"]
    names["mq"] = ["multires_q"]
    return names


@cache
def package_definitions() -> dict[str, list[object]]:
    """Each public class and function defined in the package, by its own name."""
    found: dict[str, list[object]] = {}
    for full in sorted({m for ms in package_modules().values() for m in ms}):
        module = importlib.import_module(full)
        for attr, value in vars(module).items():
            if (isinstance(value, type) or callable(value)) and \
                    getattr(value, "__module__", None) == full:
                found.setdefault(attr, []).append(value)
    return found


def fields_of(obj) -> set[str]:
    names = set()
    if dataclasses.is_dataclass(obj):
        names |= {f.name for f in dataclasses.fields(obj)}
    names |= set(getattr(obj, "_fields", ()))
    if isinstance(obj, type):
        for klass in obj.__mro__:
            names |= set(getattr(klass, "__annotations__", {}))
    return names


def attribute(obj, name: str):
    """The attribute `name` of `obj`: of a module (importing a submodule), a class or another
    object; a field of a dataclass or named tuple without a default resolves to the class."""
    if hasattr(obj, name):
        return getattr(obj, name)
    if getattr(obj, "__path__", None) is not None:  # a package: a submodule not yet imported
        try:
            return importlib.import_module(f"{obj.__name__}.{name}")
        except ModuleNotFoundError:
            return None
    if name in fields_of(obj):
        return obj
    return None


def resolves_in_package(parts: list[str]) -> bool:
    starts = [importlib.import_module(m) for m in package_modules().get(parts[0], [])]
    starts += package_definitions().get(parts[0], [])
    for start in starts:
        obj = start
        for part in parts[1:]:
            obj = attribute(obj, part)
            if obj is None:
                break
        else:
            return True
    return False


def resolves_in_settings(parts: list[str]) -> bool:
    node: object = multires_q.Config
    for part in parts:
        if not dataclasses.is_dataclass(node):
            return False
        fields = {f.name: f for f in dataclasses.fields(node)}
        if part not in fields:
            return False
        default = fields[part].default_factory if fields[part].default_factory \
            is not dataclasses.MISSING else None  # type: ignore[misc]
        node = default() if default is not None else fields[part].default
    return True


@cache
def summary_keys() -> set[tuple[str, ...]]:
    """Every key path of the pinned summary (list items skipped)."""
    paths: set[tuple[str, ...]] = set()

    def walk(node, prefix):
        if isinstance(node, dict):
            for key, value in node.items():
                paths.add((*prefix, key))
                walk(value, (*prefix, key))
        elif isinstance(node, list):
            for value in node:
                walk(value, prefix)
    walk(json.loads((ROOT / "tests" / "golden" / "default_run.json").read_text()), ())
    return paths


@cache
def script_modules() -> dict[str, Path]:
    """The modules of experiments/ and tests/ by dotted path below it (`bench.speed.panel`)
    and by their own name."""
    found: dict[str, Path] = {}
    for top in ("experiments", "tests"):
        for path in (ROOT / top).rglob("*.py"):
            dotted = ".".join(path.relative_to(ROOT / top).with_suffix("").parts)
            found[dotted] = path
            found.setdefault(path.stem, path)
        for path in (ROOT / top).rglob("__init__.py"):
            found[".".join(path.parent.relative_to(ROOT / top).parts)] = path
    return found


def defined_names(body: list[ast.stmt]) -> dict[str, list[ast.stmt]]:
    """The names a module or class body defines, each with the body of what it names."""
    names: dict[str, list[ast.stmt]] = {}
    for node in body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names[node.name] = node.body if isinstance(node, ast.ClassDef) else []
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names.update({t.id: [] for t in targets if isinstance(t, ast.Name)})
    return names


def resolves_in_scripts(parts: list[str]) -> bool:
    """A module of experiments/ or tests/ (not imported: parsed), then the names it defines
    and the attributes of the classes among them."""
    modules = script_modules()
    if parts[0] not in modules:  # a class of one of them, by its own name
        return any(resolves_in_scripts([dotted, *parts]) for dotted, path in modules.items()
                   if "." not in dotted and parts[0] in defined_names(ast.parse(
                       path.read_text()).body))
    for cut in range(len(parts), 0, -1):
        path = modules.get(".".join(parts[:cut]))
        if path is None:
            continue
        rest = parts[cut:]
        if rest and path.name == "__init__.py" and (path.parent / f"{rest[0]}.py").exists():
            return len(rest) == 1
        body = ast.parse(path.read_text()).body
        for part in rest:
            names = defined_names(body)
            if part not in names:
                return False
            body = names[part]
        return True
    return False


def unresolved(name: str) -> bool:
    parts = name.split(".")
    if parts[-1] in FILE_SUFFIXES or parts[0] in OTHER_NAMESPACES or name in NOT_TREE_NAMES:
        return False
    return not (resolves_in_package(parts) or resolves_in_settings(parts)
                or tuple(parts) in summary_keys() or resolves_in_scripts(parts))


def names_in(path: Path) -> list[tuple[int, str]]:
    text = path.read_text()
    return [(text.count("\n", 0, m.start()) + 1, m.group(1)) for m in NAME.finditer(text)]


def test_every_backticked_dotted_name_resolves():
    stale = [f"{path.relative_to(ROOT)}:{line}: `{name}`"
             for path in source_files() for line, name in names_in(path) if unresolved(name)]
    assert stale == []


@pytest.mark.parametrize("name", ["multires.Level", "params.build_levels", "maps.locate",
                                  "refine.choose_area", "agent.gama", "GridLevel.neighbours",
                                  "bench.panel", "multires_q.no_such"])
def test_a_name_that_is_not_in_the_tree_is_caught(name):
    assert unresolved(name)


@pytest.mark.parametrize("name", ["multires_q.learn", "mq.FunctionPlant", "agent.gamma",
                                  "discretization.area_cap", "limits.max_states_per_level",
                                  "GridLevel.neighbors", "area.choose_area", "core.errors",
                                  "summary.json", "jax.lax.scan", "bench.speed.panel",
                                  "perf_table.Table.begin", "conftest.MC_STANDARD_ERRORS"])
def test_names_that_are_in_the_tree_resolve(name):
    assert not unresolved(name)
