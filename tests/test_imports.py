"""Import structure: the library never imports its tools, the learners import no circle, and no
module of any package is part of a circle of imports that run when it is imported.

Read from the source (the AST of every module). For the library's and the learners' rules,
imports under ``TYPE_CHECKING`` and inside functions count as much as those at the top of a
module; the circles across all packages are those of the imports a module runs when it is
imported (at its top level, not under ``TYPE_CHECKING``), which can leave a module half-imported.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ("agile_newton", "kernels")
"""Packages that make up the library."""
TOOLS = ("train", "benchmarks")
"""Packages built on the library, which it must not import."""
PACKAGES = (*LIBRARY, *TOOLS)
"""Every package of the project."""


def module_name(path: Path, root: Path) -> str:
    """Dotted name of the module at ``path`` (a package is named by its ``__init__.py``)."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_names(path: Path, root: Path) -> list[tuple[int, str, list[str]]]:
    """Every import of a module: ``(line, module, names)``, relative imports resolved.

    ``names`` are those of ``from module import names`` (empty for ``import module``). A call
    ``importlib.import_module("name")`` with a literal name counts as ``import name``.
    """
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")
                parent = parent[: len(parent) - (node.level - 1)]
                base = ".".join([*parent, *([base] if base else [])])
            found.append((node.lineno, base, [alias.name for alias in node.names]))
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, (ast.Attribute, ast.Name))
            and (node.func.attr if isinstance(node.func, ast.Attribute) else node.func.id) == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            found.append((node.lineno, node.args[0].value, []))
    return found


def upward_imports(root: Path, packages=LIBRARY, forbidden=TOOLS) -> list[str]:
    """``file:line imports module`` for every import of a ``forbidden`` package in ``packages``."""
    bad = []
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            for line, module, names in imported_names(path, root):
                targets = [module] if module else names
                if any(t.split(".")[0] in forbidden for t in targets):
                    bad.append(f"{path.relative_to(root)}:{line} imports {module or ', '.join(names)}")
    return bad


def import_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Which modules of ``package`` each of its modules imports.

    ``from package import name`` is an edge to the submodule ``name`` where there is one, else to
    the package itself; ``from package.module import name`` is an edge to ``package.module``
    alone (not also to the package's ``__init__``, which Python runs first).
    """
    directory = root / package.replace(".", "/")
    modules = {module_name(path, root): path for path in sorted(directory.glob("*.py"))}
    graph = {}
    for name, path in modules.items():
        edges = set()
        for _, module, names in imported_names(path, root):
            candidates = [f"{module}.{n}" for n in names if f"{module}.{n}" in modules] or [module]
            edges |= {c for c in candidates if c in modules and c != name}
        graph[name] = edges
    return graph


def run_time_imports(path: Path, root: Path) -> list[tuple[int, str, list[str]]]:
    """The imports a module runs when it is imported, as :func:`imported_names` gives them.

    Those at its top level and in its top-level blocks (``try``, ``if``, a class body), not those
    inside functions or under ``if TYPE_CHECKING``.
    """
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []

    def visit(nodes) -> None:
        for node in nodes:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                continue
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                visit(node.orelse)
            elif isinstance(node, ast.Import):
                found.extend((node.lineno, alias.name, []) for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parent = package.split(".")
                    parent = parent[: len(parent) - (node.level - 1)]
                    base = ".".join([*parent, *([base] if base else [])])
                found.append((node.lineno, base, [alias.name for alias in node.names]))
            else:
                visit(ast.iter_child_nodes(node))

    visit(ast.parse(path.read_text(), filename=str(path)).body)
    return found


def packages_graph(root: Path, packages=PACKAGES) -> dict[str, set[str]]:
    """Which modules of ``packages`` (and their subpackages) each of them imports when it is imported.

    Edges as :func:`import_graph` draws them, over :func:`run_time_imports`.
    """
    modules = {module_name(path, root): path for p in packages for path in sorted((root / p).rglob("*.py"))}
    graph = {}
    for name, path in modules.items():
        edges = set()
        for _, module, names in run_time_imports(path, root):
            candidates = [f"{module}.{n}" for n in names if f"{module}.{n}" in modules] or [module]
            edges |= {c for c in candidates if c in modules and c != name}
        graph[name] = edges
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as the path ``[a, b, ..., a]``, or ``None`` if it has none."""
    state: dict[str, str] = {}  # "open" while on the DFS path, "done" after
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = "open"
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        state[node] = "done"
        path.pop()
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_library_imports_no_tool():
    assert upward_imports(ROOT) == []


def test_learners_import_no_circle():
    graph = import_graph(ROOT, "agile_newton.learn")
    assert "agile_newton.learn.ppo" in graph and "agile_newton.learn.runner" in graph
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph))


def test_no_package_imports_a_circle():
    graph = packages_graph(ROOT)
    some = {"agile_newton.search.cem", "train.leap_search", "kernels.lidar", "benchmarks.top_speed"}
    assert some <= set(graph)
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph))


def test_a_circle_across_packages_is_found_and_lazy_imports_are_not_one(tmp_path):
    _write(tmp_path, {
        "agile_newton/__init__.py": "",
        "agile_newton/a.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import train.t\n",
        "agile_newton/b.py": "def f():\n    from train import t\n",
        "agile_newton/sub/__init__.py": "",
        "agile_newton/sub/c.py": "try:\n    from train.t import x\nexcept ImportError:\n    pass\n",
        "train/__init__.py": "",
        "train/t.py": "from agile_newton import a, b\nfrom agile_newton.sub import c\n",
        "kernels/__init__.py": "",
        "benchmarks/__init__.py": "",
    })
    graph = packages_graph(tmp_path)
    assert graph["agile_newton.a"] == set() and graph["agile_newton.b"] == set()
    assert graph["agile_newton.sub.c"] == {"train.t"}
    assert find_cycle(graph) == ["agile_newton.sub.c", "train.t", "agile_newton.sub.c"]


def test_algorithms_do_not_know_the_runner():
    graph = import_graph(ROOT, "agile_newton.learn")
    for algorithm in ("ppo", "ars"):
        assert not graph[f"agile_newton.learn.{algorithm}"] & {
            "agile_newton.learn.runner",
            "agile_newton.learn.trainer",
            "agile_newton.learn",
        }


def _write(root: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


@pytest.mark.parametrize(
    "algorithm",
    [
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from lib.learn.runner import step\n",
        "def act():\n    from . import runner\n",
        "from .runner import step\n",
    ],
)
def test_a_circle_is_found(tmp_path, algorithm):
    _write(tmp_path, {
        "lib/__init__.py": "",
        "lib/learn/__init__.py": "from lib.learn.algo import act\n",
        "lib/learn/algo.py": algorithm,
        "lib/learn/runner.py": "import lib.learn.algo\n",
        "lib/learn/leaf.py": "from lib.learn import algo\n",
    })
    graph = import_graph(tmp_path, "lib.learn")
    assert graph["lib.learn.leaf"] == {"lib.learn.algo"} and graph["lib.learn"] == {"lib.learn.algo"}
    assert find_cycle(graph) == ["lib.learn.algo", "lib.learn.runner", "lib.learn.algo"]


def test_an_import_of_a_tool_is_found(tmp_path):
    _write(tmp_path, {
        "agile_newton/__init__.py": "",
        "agile_newton/a.py": "import typing\nif typing.TYPE_CHECKING:\n    from train.x import Y\n",
        "agile_newton/b.py": "def f():\n    import benchmarks.throughput\n",
        "agile_newton/c.py": "import importlib\nm = importlib.import_module('train.stage')\n",
        "agile_newton/d.py": "from train import checkpoint\nimport trainer_lib\n",
        "kernels/__init__.py": "",
    })
    assert upward_imports(tmp_path) == [
        "agile_newton/a.py:3 imports train.x",
        "agile_newton/b.py:2 imports benchmarks.throughput",
        "agile_newton/c.py:2 imports train.stage",
        "agile_newton/d.py:1 imports train",
    ]
