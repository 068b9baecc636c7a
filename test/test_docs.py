"""The docs cannot drift from the schema: every parameter table in docs/*.md is the one that
the ParamSpecs and config/ give, every key of every config file has a ParamSpec, and every
schema has its table somewhere in the docs."""

import re

import pytest
from support import REPO

from pfh_ros.docs import DIAGNOSTICS, SECTION, config_values, diagnostics_tables, stale, tables

#: The file whose schema an overlay's keys belong to.
OVERLAYS = {"actuator_realistic.yaml": "actuator.yaml"}


def test_every_generated_table_is_up_to_date():
    assert stale(REPO / "docs") == [], "run: .venv/bin/python -m pfh_ros.docs"


def test_every_config_key_has_a_spec():
    known, nodes = {}, {}
    for table in tables():
        known.setdefault(table.file, set()).update(table.prefix + name for name in table.specs)
        nodes[table.file] = table.node
    unspecified = set()
    for path in sorted((REPO / "config").glob("*.yaml")):
        schema = OVERLAYS.get(path.name, path.name)
        assert schema in known, f"{path.name}: no table covers this file"
        keys = config_values(path.name, nodes[schema])
        unspecified |= {(schema, key) for key in keys if key not in known[schema]}
    assert unspecified == set()


def test_every_table_is_in_the_docs():
    shown = set()
    for path in (REPO / "docs").glob("*.md"):
        shown |= {(m["file"], m["name"]) for m in SECTION.finditer(path.read_text())}
    assert {(t.file, t.name) for t in tables()} <= shown


def test_every_diagnostics_table_is_in_the_docs():
    shown = set()
    for path in (REPO / "docs").glob("*.md"):
        shown |= {m["name"] for m in DIAGNOSTICS.finditer(path.read_text())}
    assert set(diagnostics_tables()) <= shown


def test_no_file_points_outside_the_repository():
    outside = "shared"  # spelt apart, so that this file does not name it
    pattern = re.compile(rf"\.\./{outside}|/work/{outside}")
    tracked = [
        p
        for p in REPO.rglob("*")
        if p.is_file()
        and p.suffix in {".md", ".py", ".yaml", ".txt", ".xml", ".cfg", ".ini", ".toml"}
        and not {".venv", ".git", "out", "build", "install", "log"}
        & set(p.relative_to(REPO).parts)
    ]
    assert [str(p) for p in tracked if pattern.search(p.read_text(errors="replace"))] == []


def test_the_docs_python_examples_run(capsys):
    """Each ```python block of docs/*.md that needs no ROS graph runs as written; the model's
    prints the paper's PHA stroke (10.104 mm, docs/model.md)."""
    printed = {}
    for path in sorted((REPO / "docs").glob("*.md")):
        for code in re.findall(r"```python\n(.*?)```", path.read_text(), re.S):
            if "rclpy" not in code:
                exec(compile(code, f"{path.name} example", "exec"), {})
                printed.setdefault(path.name, []).append(capsys.readouterr().out)
    assert float(printed["model.md"][0]) == pytest.approx(10.104e-3, rel=1e-4)
