"""docs/configuration.md's table of every setting, rendered from the typed schema.

`python experiments/config_doc.py` rewrites the table between its markers in
docs/configuration.md; tests/test_docs.py fails when it is stale. Each dataclass of
`multires_q.settings.schema` is one section (`Config`'s groups in order, a nested one such as
`dqn.tuning` after its parent, the job's own settings last) and each field one row: its dotted
name, its default and what the schema says of it, the comment lines right above the field and
the comment after it. A field without a comment is an error: the schema is the one place each
setting is explained.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import io
import sys
import tokenize
from pathlib import Path
from typing import NamedTuple

from perf_table import updated

from multires_q.settings import schema

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "configuration.md"
BEGIN = ("<!-- settings-table:begin (experiments/config_doc.py renders this from "
         "multires_q/settings/schema.py) -->")
END = "<!-- settings-table:end -->"


class Markers(NamedTuple):
    """Where the table sits in the doc (what `perf_table.updated` reads of a table)."""

    begin: str = BEGIN
    end: str = END


def field_comments(source: str) -> dict[tuple[str, str], str]:
    """{(class name, field name): its comment} of every annotated field in `source`."""
    comments = {}  # line -> (text, whether the line holds only the comment)
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = (tok.string.lstrip("#").strip(),
                                      tok.line.strip().startswith("#"))
    out = {}
    for node in ast.parse(source).body:
        if not isinstance(node, ast.ClassDef):
            continue
        for stmt in node.body:
            if not (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)):
                continue
            above, line = [], stmt.lineno - 1
            while comments.get(line, ("", False))[1]:
                above.insert(0, comments[line][0])
                line -= 1
            after = comments.get(stmt.end_lineno)
            parts = above + ([after[0]] if after and not after[1] else [])
            out[(node.name, stmt.target.id)] = " ".join(parts)
    return out


def value(v) -> str:
    """A default as it is written on the command line (YAML)."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, list | tuple):
        return "[" + ", ".join(value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {value(x)}" for k, x in v.items()) + "}"
    return str(v)


def setting_comment(comments: dict, cls: type, name: str) -> str:
    """The comment of field `name` where `cls` or the class it inherits it from defines it."""
    for owner in cls.__mro__:
        if (owner.__name__, name) in comments:
            text = comments[(owner.__name__, name)]
            if not text:
                raise ValueError(f"{owner.__name__}.{name} has no comment: say what it is "
                                 f"beside it in {inspect.getsourcefile(schema)}")
            return text
    raise ValueError(f"{cls.__name__}.{name} is not in {inspect.getsourcefile(schema)}")


def _summary(cls: type) -> str:
    """The first paragraph of a dataclass's docstring, on one line."""
    return " ".join(inspect.getdoc(cls).split("\n\n")[0].split())


def _sections(cls: type, prefix: str) -> list[tuple[str, type, list[dataclasses.Field]]]:
    """(dotted group, dataclass, its plain fields) for `cls` and then its nested groups."""
    nested = [f for f in dataclasses.fields(cls) if dataclasses.is_dataclass(f.default_factory)]
    plain = [f for f in dataclasses.fields(cls) if f not in nested]
    out = [(prefix, cls, plain)] if plain and prefix else []
    for f in nested:
        out += _sections(f.default_factory, f"{prefix}{f.name}.")
    if not prefix:  # the root: the job's own settings after the groups
        out.append(("", cls, plain))
    return out


def render() -> str:
    """The settings table, with its markers."""
    comments = field_comments(inspect.getsource(schema))
    lines = [BEGIN]
    for prefix, cls, fields in _sections(schema.Config, ""):
        instance = cls()
        lines += ["", f"#### `{prefix.rstrip('.')}`" if prefix else "#### The job itself", "",
                  _summary(cls), "", "| setting | default | meaning |", "|---|---|---|"]
        for f in fields:
            why = setting_comment(comments, cls, f.name).replace("|", "\\|")
            lines.append(f"| `{prefix}{f.name}` | `{value(getattr(instance, f.name))}` | {why} |")
    lines += ["", END]
    return "\n".join(lines)


def stale() -> bool:
    """Whether docs/configuration.md's table differs from what the schema renders."""
    text = DOC.read_text()
    return updated(text, Markers(), render()) != text


def main(argv=None) -> int:
    """Rewrite the table in docs/configuration.md, or with --check only compare it."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="exit 1 if the table is stale")
    if parser.parse_args(argv).check:
        if stale():
            print(f"{DOC}'s settings table is stale: run python experiments/config_doc.py")
            return 1
        return 0
    text = DOC.read_text()
    new = updated(text, Markers(), render())
    if new != text:
        DOC.write_text(new)
        print(f"rewrote the settings table in {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
