"""docs/: the rendered tables are the render of the committed benchmark files and of the schema,
and links hold."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
sys.path.insert(0, str(ROOT / "experiments"))
import config_doc  # noqa: E402
import perf_table  # noqa: E402

TABLES = perf_table.TABLES
PIPE = re.compile(r"(?<!\\)\|")  # a cell border, not an escaped | inside a cell


@pytest.mark.parametrize("table", TABLES.values(), ids=lambda t: t.name)
def test_a_rendered_table_is_the_render_of_the_committed_benchmark_files(table):
    text = table.doc.read_text()
    assert text.count(table.begin) == 1 and text.count(table.end) == 1
    assert perf_table.updated(text, table, perf_table.render(table)) == text, (
        f"{table.doc.name}'s {table.name} table is stale: run python experiments/perf_table.py")


def _bench_dir_with(tmp_path: Path, name: str, doc: dict) -> Path:
    """A benchmarks/ whose files are the committed ones but name, which holds doc."""
    for path in perf_table.BENCHMARKS.glob("*.json"):
        (tmp_path / path.name).symlink_to(path)
    (tmp_path / name).unlink()
    (tmp_path / name).write_text(json.dumps(doc))
    return tmp_path


def test_only_the_table_of_a_changed_benchmark_file_is_stale(tmp_path):
    assert perf_table.stale() == []
    bound = json.loads((perf_table.BENCHMARKS / "bound.json").read_text())
    bound["experiments"]["three_dof"]["max_success"]["composite"] = 0.5
    assert perf_table.stale(_bench_dir_with(tmp_path, "bound.json", bound)) == [TABLES["bound"]]


def test_the_settings_table_is_the_render_of_the_schema():
    text = config_doc.DOC.read_text()
    assert text.count(config_doc.BEGIN) == 1 and text.count(config_doc.END) == 1
    assert not config_doc.stale(), (
        "docs/configuration.md's settings table is stale: run python experiments/config_doc.py")


def test_a_setting_without_a_comment_in_the_schema_is_an_error():
    source = "class C:\n    documented: int = 1  # what it is\n    # above it\n    too: int = 2\n" \
             "    bare: int = 3\n"
    assert config_doc.field_comments(source) == {("C", "documented"): "what it is",
                                                 ("C", "too"): "above it", ("C", "bare"): ""}
    with pytest.raises(ValueError, match="Bare.bare has no comment"):
        config_doc.setting_comment({("Bare", "bare"): ""}, type("Bare", (), {}), "bare")


def test_the_performance_table_says_not_met_where_a_target_is_missed(tmp_path):
    run = json.loads((perf_table.BENCHMARKS / "run.json").read_text())
    run["warm"]["wall_s"] = run["targets"]["warm_wall_s"] + 0.1
    (tmp_path / "run.json").write_text(json.dumps(run))
    table = perf_table.render(TABLES["perf"], tmp_path)
    warm = next(line for line in table.splitlines() if line.startswith("| default run, warm"))
    assert warm.endswith("**not met** |")
    assert "| panel | not measured (no `panel.json`) | | |" in table.splitlines()


@pytest.mark.parametrize("table", TABLES.values(), ids=lambda t: t.name)
def test_without_its_files_a_table_is_one_not_measured_row_per_file(table, tmp_path):
    lines = perf_table.render(table, tmp_path).splitlines()
    assert lines[0] == table.begin and lines[-1] == table.end
    header, align, *rows = lines[1:-1]
    assert len(rows) == len(table.parts)
    for part, row in zip(table.parts, rows, strict=True):
        why = f"`{part.key}` in `{part.source}`" if part.key else f"`{part.source}`"
        assert f"not measured (no {why}) |" in row
        assert len(PIPE.findall(row)) == len(PIPE.findall(header)) == len(PIPE.findall(align))


def test_the_plants_table_says_why_xfoil_was_not_measured(tmp_path):
    (tmp_path / "plants.json").write_text(json.dumps(
        {"viscous_vs_xfoil": {"xfoil": {"skipped": "no `xfoil` on PATH"}}}))
    rows = perf_table.render(TABLES["plants"], tmp_path).splitlines()[3:-1]
    assert rows == ["| not measured (no `xfoil` on PATH) |" + " |" * 6]


def test_a_table_refuses_an_alignment_that_does_not_fit_its_columns():
    with pytest.raises(ValueError, match="align 'lr'"):
        perf_table.Table("x", DOCS / "x.md", ("a", "b", "c"), "lr", ())


def _ndim_rows(bench_dir: Path) -> dict[str, str]:
    rows = perf_table.render(TABLES["ndim"], bench_dir).splitlines()[3:-1]
    return {row.split(" | ")[0].strip("| `"): row for row in rows}


def test_the_ndim_table_follows_the_numbers_in_ndim_json(tmp_path):
    ndim = json.loads((perf_table.BENCHMARKS / "ndim.json").read_text())
    before = _ndim_rows(perf_table.BENCHMARKS)
    assert "**0.987** [0.981, 0.992]" in before["three_dof"]
    ndim["experiments"]["three_dof"]["composite_success"]["mean"] = 0.9512
    ndim["experiments"]["four_dof"]["levels"][1]["states"] = 30977
    (tmp_path / "ndim.json").write_text(json.dumps(ndim))
    after = _ndim_rows(tmp_path)
    assert "**0.951** [0.981, 0.992]" in after["three_dof"]
    assert after["three_dof"].endswith("composite ≥ 0.97: **not met** |")  # below its target
    assert "3,575 + 30,977 + 30,976" in after["four_dof"]
    assert after["four_dof"].replace("30,977", "30,976") == before["four_dof"]


def test_the_ndim_table_says_when_ndim_json_is_missing(tmp_path):
    assert "not measured (no `ndim.json`)" in perf_table.render(TABLES["ndim"], tmp_path)


def test_the_bound_table_follows_the_numbers_in_bound_json(tmp_path):
    bound = json.loads((perf_table.BENCHMARKS / "bound.json").read_text())
    bound["experiments"]["four_dof"]["max_success"]["composite"] = 0.9012345
    (tmp_path / "bound.json").write_text(json.dumps(bound))
    best = [row for row in perf_table.render(TABLES["bound"], tmp_path).splitlines()
            if row.startswith("| `four_dof` | best of any policy")]
    assert len(best) == 1 and "| **90.12 %** |" in best[0]
    assert "not measured (no `bound.json`)" in perf_table.render(TABLES["bound"],
                                                                 tmp_path / "absent")


# ---- links --------------------------------------------------------------------------------------

OWN_DOCS = [ROOT / "README.md", ROOT / "CHANGELOG.md"] + sorted(
    p for p in DOCS.glob("*.md") if p.name != "architecture.md")  # architecture: its own owner
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _anchor(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    return {_anchor(h) for h in re.findall(r"^#+ (.+)$", path.read_text(), flags=re.M)}


def test_the_readme_links_every_docs_file():
    linked = set(LINK.findall((ROOT / "README.md").read_text()))
    assert [p.name for p in sorted(DOCS.glob("*.md")) if f"docs/{p.name}" not in linked] == []


@pytest.mark.parametrize("path", OWN_DOCS, ids=lambda p: p.name)
def test_every_relative_link_points_at_a_file_and_heading_that_exist(path):
    broken = []
    for target in LINK.findall(path.read_text()):
        if re.match(r"^[a-z]+:", target):
            continue
        file, _, anchor = target.partition("#")
        dest = (path.parent / file).resolve() if file else path
        if not dest.exists() or (anchor and anchor not in _anchors(dest)):
            broken.append(target)
    assert broken == []
