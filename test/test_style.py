"""The repository's style, checked as the ament_python template's test_flake8 checks flake8:
``ruff check`` and ``ruff format --check`` (the pinned ruff, its settings in ``ruff.toml``)
pass on every file, or the test fails with what they report."""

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
