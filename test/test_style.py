"""The repository's style, checked as the ament_python template's test_flake8 checks flake8:
``ruff check`` and ``ruff format --check`` (the pinned ruff, its settings in ``ruff.toml``)
pass on every file, or the test fails with what they report; and no module of the package is
over 500 lines without saying why at its top (issue 16)."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def ruff(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ruff", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    "args",
    [("check", "--no-fix", "--output-format", "concise", "."), ("format", "--check", ".")],
    ids=["check", "format"],
)
def test_ruff(args):
    result = ruff(*args)
    if result.returncode != 0:
        pytest.fail(f"ruff {' '.join(args)}:\n{result.stdout}{result.stderr}", pytrace=False)


#: The most lines a module of pfh_ros/ has without a reason in its docstring.
MAX_LINES = 500


def test_no_module_is_over_500_lines_without_its_reason_at_the_top():
    """A longer module's docstring says why it is longer than 500 lines (naming them)."""
    unexplained = []
    for path in sorted((ROOT / "pfh_ros").rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        lines = len(text.splitlines())
        docstring = ast.get_docstring(ast.parse(text)) or ""
        if lines > MAX_LINES and f"{MAX_LINES} lines" not in docstring:
            unexplained.append(f"{path.relative_to(ROOT)}: {lines} lines")
    assert not unexplained, f"over {MAX_LINES} lines, no reason at the top: {unexplained}"
