"""The public surface: one kind of name at the top level, lazy at run time, visible to tools.

`multires_q/__init__.py` keeps a lazy table (`_EXPORTS`, PEP 562) and the same names as
explicit imports under `if TYPE_CHECKING:`; these tests keep the two equal, check that a type
checker (mypy, in process) resolves every name to its real definition, and that the legal and
citation files say what the README and pyproject say.
"""

from __future__ import annotations

import ast
import inspect
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import yaml

import multires_q

ROOT = Path(__file__).resolve().parents[1]
INIT = ROOT / "multires_q" / "__init__.py"


def tables(source: str) -> tuple[dict[str, str], dict[str, str]]:
    """(the lazy `_EXPORTS` table, the `if TYPE_CHECKING:` imports) of an `__init__`'s source.

    Both as {name: module relative to the package}; an import counts only in the explicit
    re-export form `from multires_q.m import x as x`.
    """
    tree = ast.parse(source)
    lazy = next(ast.literal_eval(node.value) for node in tree.body if isinstance(node, ast.Assign)
                and [getattr(t, "id", None) for t in node.targets] == ["_EXPORTS"])
    block = next(node for node in tree.body if isinstance(node, ast.If)
                 and getattr(node.test, "id", None) == "TYPE_CHECKING")
    typed = {}
    for node in block.body:
        assert isinstance(node, ast.ImportFrom) and node.module.startswith("multires_q."), (
            ast.unparse(node))
        for alias in node.names:
            assert alias.asname == alias.name, f"{ast.unparse(node)}: write `x as x`"
            typed[alias.name] = node.module.removeprefix("multires_q.")
    return lazy, typed


def test_the_typing_block_imports_exactly_the_lazy_table():
    lazy, typed = tables(INIT.read_text())
    assert typed == lazy
    assert multires_q.__all__ == sorted(lazy)


def test_a_name_added_to_the_lazy_table_without_its_typing_entry_is_caught():
    source = INIT.read_text().replace('_EXPORTS = {\n', '_EXPORTS = {\n    "Foo": "core.io",\n', 1)
    lazy, typed = tables(source)
    assert set(lazy) - set(typed) == {"Foo"} and set(typed) - set(lazy) == set()


def test_the_top_level_holds_the_entry_point_the_plants_and_the_config_only():
    assert multires_q.__all__ == [
        "Axis", "Config", "ConfigError", "FunctionPlant", "LearnResult", "NeuralFoilPlant",
        "Output", "PanelPlant", "Plant", "PlantError", "float64", "learn"]
    for building_block in ("build_hierarchy", "train_chunks", "init_learner", "refine",
                           "single_resolution_counts", "lift_table"):
        with pytest.raises(AttributeError, match=building_block):
            getattr(multires_q, building_block)


@pytest.mark.parametrize("name", multires_q.__all__)
def test_each_top_level_name_is_taken_from_the_module_that_defines_it(name):
    module = f"multires_q.{tables(INIT.read_text())[0][name]}"
    assert getattr(multires_q, name).__module__ == module


def test_importing_the_package_imports_no_submodule_until_a_name_is_used(tmp_path):
    code = """
import json, sys
import multires_q
before = sorted(m for m in sys.modules if m.startswith("multires_q"))
multires_q.Config
after = sorted(m for m in sys.modules if m.startswith("multires_q"))
print(json.dumps([before, after]))
"""
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120, check=True).stdout
    before, after = json.loads(out.strip().splitlines()[-1])
    assert before == ["multires_q", "multires_q.core", "multires_q.core.exports"]
    assert "multires_q.settings.schema" in after
    assert not [m for m in after if m.startswith(("multires_q.experiment", "multires_q.aero"))]


def test_mypy_resolves_every_public_name_to_its_definition(tmp_path):
    """mypy (in process) sees each name as the real def or class, and no building block.

    Only the table's modules are read (silently); everything they import is skipped, and no
    site-packages are searched, so this checks the worktree's package in a few seconds.
    """
    api = pytest.importorskip("mypy.api")
    lazy, _ = tables(INIT.read_text())
    homes = ",".join(["multires_q"] + sorted({f"multires_q.{m}" for m in lazy.values()}))
    (tmp_path / "mypy.ini").write_text(
        f"[mypy]\nmypy_path = {ROOT}\nfollow_imports = skip\nno_site_packages = True\n"
        f"no_implicit_reexport = True\ncache_dir = {tmp_path / 'cache'}\n"
        f"[mypy-{homes}]\nfollow_imports = silent\n")
    names = multires_q.__all__
    probe = tmp_path / "probe.py"
    probe.write_text("import multires_q as mq\n"
                     + "".join(f"reveal_type(mq.{n})\n" for n in names)
                     + "mq.build_hierarchy\n")
    out, err, _ = api.run(["--config-file", str(tmp_path / "mypy.ini"), str(probe)])
    revealed = dict(re.findall(r"probe\.py:(\d+): note: Revealed type is \"(.*)\"", out))
    errors = re.findall(r"probe\.py:(\d+): error: (.*)", out)
    assert errors == [(str(len(names) + 2), 'Module has no attribute "build_hierarchy"  '
                                            '[attr-defined]')], out + err
    for line, name in enumerate(names, start=2):
        shown = revealed[str(line)]
        obj = getattr(multires_q, name)
        if inspect.isclass(obj):  # a class shows as its constructor, returning the class
            assert f"multires_q.{lazy[name]}.{name}" in shown, (name, shown)
        else:
            assert shown.startswith("def "), (name, shown)


# ---- the legal and citation files -------------------------------------------------------------
def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _readme_bibtex() -> dict[str, str]:
    text = (ROOT / "README.md").read_text()
    cite = text[text.index("## Cite\n"):]
    (entry,) = re.findall(r"```bibtex\n(.*?)```", cite, flags=re.S)
    return dict(re.findall(r"^\s*(\w+)\s*=\s*\{(.*)\},?$", entry, flags=re.M))


def test_the_license_is_apache_2_in_the_file_and_the_package_metadata():
    text = (ROOT / "LICENSE").read_text()
    assert "Apache License\n                           Version 2.0, January 2004" in text
    assert "END OF TERMS AND CONDITIONS" in text and len(text.splitlines()) == 202
    assert "   Copyright 2026 The multires_q authors\n" in text
    assert _pyproject()["license"] == "Apache-2.0"
    assert _pyproject()["license-files"] == ["LICENSE"]


def test_citation_cff_has_the_required_keys_and_cites_the_readmes_paper():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0"
    assert {"cff-version", "message", "title", "authors"} <= set(cff) and cff["authors"]
    assert cff["version"] == _pyproject()["version"] == multires_q.__version__
    assert cff["license"] == _pyproject()["license"]
    paper, bib = cff["preferred-citation"], _readme_bibtex()
    assert paper["type"] == "conference-paper"
    assert paper["title"] == bib["title"].replace("{", "").replace("}", "")
    assert [f"{a['family-names']}, {a['given-names']}" for a in paper["authors"]] == (
        bib["author"].split(" and "))
    assert paper["collection-title"] == bib["booktitle"]
    assert str(paper["year"]) == bib["year"]
