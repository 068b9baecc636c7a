"""The package's import graph has no circle: read from the source with :mod:`ast` (every
``import``, at the top or inside a function), and checked by Python itself, each module imported
first in a fresh interpreter, and all of them in shuffled orders."""

import ast
import json
import subprocess
import sys
import textwrap
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "pfh_ros"


def modules(root: Path) -> dict[str, Path]:
    """Dotted name of every module of the package at ``root`` (a package is its __init__)."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The package's modules that module ``name`` imports: ``import a.b`` names a.b,
    ``from a import b`` names a.b when that is a module, else a; relative imports resolved."""
    is_package = path.name == "__init__.py"
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                here = name.split(".") if is_package else name.split(".")[:-1]
                anchor = here[: len(here) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            targets = [
                f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names
            ]
        else:
            continue
        out.update(t for t in targets if t in known and t != name)
    return out


def cycles(root: Path) -> list[list[str]]:
    """Every strongly connected group of more than one module (Tarjan), each as a circle of
    names that import each other."""
    found = modules(root)
    graph = {n: imports(n, p, set(found)) for n, p in found.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    groups = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return groups


def test_the_graph_reader_finds_a_planted_circle(tmp_path):
    """A copy of the circle the model had (an implementation importing the protocol, whose
    factory imports the implementation inside a function), with relative imports and a leaf."""
    pkg = tmp_path / "pkg"
    (pkg / "model").mkdir(parents=True)
    files = {
        "__init__.py": "",
        "leaf.py": "STAGES = ('psa', 'apa', 'pha')\n",
        "model/__init__.py": "",
        "model/protocol.py": "def make():\n    from pkg.model import linear\n",
        "model/linear.py": "from .protocol import make\nfrom ..leaf import STAGES\n",
        "user.py": "from pkg.model import linear\nimport pkg.leaf\n",
    }
    for rel, text in files.items():
        (pkg / rel).write_text(text)
    assert cycles(pkg) == [["pkg.model.linear", "pkg.model.protocol"]]
    (pkg / "model/protocol.py").write_text("from pkg.leaf import STAGES\n")
    assert cycles(pkg) == []
    known = set(modules(pkg))
    assert imports("pkg.model.linear", pkg / "model/linear.py", known) == {
        "pkg.model.protocol",
        "pkg.leaf",
    }


def test_no_module_imports_one_that_imports_it_back():
    assert cycles(PACKAGE) == []


# Run in a fresh interpreter: the third-party libraries the package uses (and the submodules
# a ``from`` import names, such as scipy.stats) are imported once, as they are not under test;
# then a forked child per module imports that module first, and a child per seed imports every
# module in a shuffled order.
CHILDREN = textwrap.dedent(
    """
    import importlib, json, os, random, sys, traceback
    names, third_party = json.loads(sys.argv[1])
    for lib in third_party:
        try:
            importlib.import_module(lib)
        except Exception:
            pass
    assert not [m for m in sys.modules if m.split(".")[0] == "pfh_ros"]

    def child(order):
        pid = os.fork()
        if pid == 0:
            try:
                for name in order:
                    importlib.import_module(name)
            except BaseException:
                traceback.print_exc()
                os._exit(1)
            os._exit(0)
        return os.waitpid(pid, 0)[1] == 0

    failed = [n for n in names if not child([n])]
    for seed in range(3):
        order = list(names)
        random.Random(seed).shuffle(order)
        if not child(order):
            failed.append(f"all, shuffled with seed {seed}")
    print(json.dumps(failed))
    """
)


def test_each_module_imports_first_in_a_fresh_interpreter_and_all_in_any_order():
    found = modules(PACKAGE)
    third_party = set()
    for path in found.values():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                third_party.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                third_party.add(node.module)
                third_party.update(f"{node.module}.{a.name}" for a in node.names)
    third_party = sorted(m for m in third_party if m.split(".")[0] != "pfh_ros")
    result = subprocess.run(
        [sys.executable, "-c", CHILDREN, json.dumps([sorted(found), third_party])],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout) == [], result.stderr
