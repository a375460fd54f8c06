"""The package's layers point one way: read from the source's imports, not from a document.

Every import of a multires_q module anywhere in a module (at the top or inside a function) is
checked: a subpackage imports only the layers below it (siblings of one rank do not import each
other), the module graph has no cycle, and no module takes another's underscore name. The layer
map is the one `docs/architecture.md` documents, and that page lists every module.
"""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "multires_q"
# Bottom up; one rank may hold several subpackages, which then do not import each other.
LAYERS = (("core",), ("xla",), ("aero", "discretization"), ("plants",), ("learning", "agents"),
          ("drivers", "operational"),
          ("settings",), ("envs", "reporting"), ("experiment",), ("testing",))
RANK = {sub: rank for rank, subs in enumerate(LAYERS) for sub in subs}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def all_modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


MODULES = all_modules()


def imported(path: Path) -> list[tuple[str, list[str], int]]:
    """(module imported, names taken from it, line) for every multires_q import in the file."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names
                    if a.name.startswith("multires_q")]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("multires_q"):
            names = [a.name for a in node.names]
            # `from multires_q.aero import panel` imports the module multires_q.aero.panel
            subs = [n for n in names if f"{node.module}.{n}" in MODULES]
            out += [(f"{node.module}.{n}", [], node.lineno) for n in subs]
            rest = [n for n in names if n not in subs]
            if rest or not subs:
                out.append((node.module, rest, node.lineno))
    return out


def layer(module: str) -> str | None:
    """The subpackage a module belongs to (None for the package's own __init__)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def graph() -> dict[str, set[str]]:
    return {m: {target for target, _, _ in imported(p) if target in MODULES and target != m}
            for m, p in MODULES.items()}


def test_every_module_belongs_to_a_known_layer():
    assert {layer(m) for m in MODULES} - {None} == set(RANK)


def test_no_layer_imports_one_above_it_or_a_sibling_of_its_rank():
    bad = []
    for m, path in MODULES.items():
        own = layer(m)
        if own is None:  # the package's facade re-exports names lazily, by string
            continue
        for target, _, line in imported(path):
            other = layer(target)
            if other is None:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports the package facade")
            elif other != own and RANK[other] >= RANK[own]:
                bad.append(f"{path.relative_to(ROOT)}:{line}: {own} imports {target}")
    assert bad == []


def test_the_module_graph_has_no_cycle():
    edges, state, cycles = graph(), {}, []

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(edges[node]):
            if state.get(nxt) == "open":
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, [*stack, nxt])
        state[node] = "done"

    for node in sorted(edges):
        if node not in state:
            visit(node, [node])
    assert cycles == []


def test_no_module_takes_another_modules_underscore_names():
    bad = []
    for m, path in MODULES.items():
        tree = ast.parse(path.read_text())
        modules = {}  # local name -> imported multires_q module
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith(
                    "multires_q"):
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        bad.append(f"{m}:{node.lineno} from {node.module} import {a.name}")
                    if f"{node.module}.{a.name}" in MODULES:
                        modules[a.asname or a.name] = f"{node.module}.{a.name}"
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("multires_q") and a.asname:
                        modules[a.asname] = a.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in modules and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                bad.append(f"{m}:{node.lineno} {modules[node.value.id]}.{node.attr}")
    assert bad == []


def test_the_checks_catch_an_upward_import_a_cycle_and_a_private_name(tmp_path, monkeypatch):
    """The three checks above fail on a tree that breaks each rule (so they can fail at all)."""
    fake = tmp_path / "multires_q"
    for sub in RANK:
        (fake / sub).mkdir(parents=True)
        (fake / sub / "__init__.py").write_text("")
    (fake / "__init__.py").write_text("")
    (fake / "core" / "a.py").write_text("from multires_q.learning import b\n")  # upward
    (fake / "learning" / "b.py").write_text("from multires_q.learning.c import _hidden\n")
    (fake / "learning" / "c.py").write_text("from multires_q.learning import b\n_hidden = 1\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    monkeypatch.setattr(__import__(__name__), "PACKAGE", fake)
    monkeypatch.setattr(__import__(__name__), "MODULES", all_modules())
    for check in (test_no_layer_imports_one_above_it_or_a_sibling_of_its_rank,
                  test_the_module_graph_has_no_cycle,
                  test_no_module_takes_another_modules_underscore_names):
        with pytest.raises(AssertionError):
            check()


def test_the_architecture_page_lists_every_module_under_its_layer():
    text = (ROOT / "docs" / "architecture.md").read_text()
    missing = [m for m in MODULES if m.count(".") == 2 and f"`{m.split('.', 1)[1]}`" not in text]
    assert missing == []
    for subs in LAYERS:  # the layer table names the subpackages in this order
        for sub in subs:
            assert f"`{sub}/`" in text, sub


def test_the_subpackages_describe_their_layer_and_leave_the_module_list_to_that_page():
    # One list of modules, the architecture page's (checked above): a list in an __init__'s
    # docstring goes stale when a module moves.
    listing = [sub for sub in sorted({m.split(".")[1] for m in MODULES if m.count(".") == 2})
               if re.search(r"^\s*Modules?:", importlib.import_module(
                   f"multires_q.{sub}").__doc__ or "", re.M)]
    assert listing == []
    undocumented = [sub for sub in sorted({m.split(".")[1] for m in MODULES if m.count(".") == 2})
                    if not (importlib.import_module(f"multires_q.{sub}").__doc__ or "").strip()]
    assert undocumented == []


@pytest.mark.parametrize("name", importlib.import_module("multires_q").__all__)
def test_every_public_name_of_the_package_resolves(name):
    import multires_q

    assert getattr(multires_q, name) is not None


# The internals tests may reach, each a kernel worth testing on its own (a quadrature's
# weights, the exact quantiles, one reassociated sum, the cache's switch); no others.
TEST_INTERNALS = {
    "multires_q.aero.fit._chebyshev_weights", "multires_q.core.stats._normal_quantile",
    "multires_q.core.stats._t_quantile", "multires_q.learning.streaming._return_sum",
    "multires_q.reporting.plots._legend_loc", "multires_q.xla.aot._state",
}


def test_the_tests_reach_only_the_named_internals():
    used = set()
    for path in sorted((ROOT / "tests").glob("*.py")):
        tree = ast.parse(path.read_text())
        modules = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("multires_q"):
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        used.add(f"{node.module}.{a.name}")
                    modules[a.asname or a.name] = f"{node.module}.{a.name}"
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in modules and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                used.add(f"{modules[node.value.id]}.{node.attr}")
    assert used == TEST_INTERNALS
