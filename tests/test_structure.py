"""The rooms of orl_cli (README's map): imports point one way, down; no cycle between modules,
counting imports inside functions (``if TYPE_CHECKING:`` blocks exempt); no private name taken
from another room; matplotlib only in figures, typer only in cli, gymnasium only in gym, dask
only in experiments/cluster.py. The import-linter contracts of pyproject.toml say the same for
the rooms (``make lint``) and are run here too."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "orl_cli"
# top to bottom; a room imports only rooms after it, and siblings (one tuple) not each other
ROOMS = (
    ("__main__",),
    ("cli",),
    ("figures",),
    ("report",),
    ("experiments",),
    ("store",),
    ("online", "gym"),
    ("estimators",),
    ("datasets",),
    ("planning",),
    ("world",),
    ("labels", "utils"),
    ("errors", "version"),
)
RANK = {room: i for i, rooms in enumerate(ROOMS) for room in rooms}
LEAVES = {"__init__", "__main__", "errors", "labels", "version"}  # modules of orl_cli itself
ONLY_IN = {  # third-party package -> the only place that may import it
    "matplotlib": "orl_cli.figures",
    "typer": "orl_cli.cli",
    "click": "orl_cli.cli",
    "gymnasium": "orl_cli.gym",
    "minigrid": "orl_cli.gym",
    "minari": "orl_cli.gym",
    "dask": "orl_cli.experiments.cluster",
    "distributed": "orl_cli.experiments.cluster",
}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports(tree: ast.AST):
    """Every import statement of a module, at any depth, but those under TYPE_CHECKING."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and is_type_checking(node):
            stack.extend(node.orelse)
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def targets(module: str, node) -> list[tuple[str, str | None]]:
    """(imported module, name taken from it or None) of one import statement."""
    if isinstance(node, ast.Import):
        return [(a.name, None) for a in node.names]
    package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
    if node.level:
        base = package.split(".")[: len(package.split(".")) - node.level + 1]
        source = ".".join(base + ([node.module] if node.module else []))
    else:
        source = node.module
    out = []
    for alias in node.names:
        sub = f"{source}.{alias.name}"
        out.append((sub, None) if sub in MODULES else (source, alias.name))
    return out


def graph() -> dict[str, set[tuple[str, str | None]]]:
    edges = {}
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        edges[module] = {t for node in imports(tree) for t in targets(module, node)}
    return edges


EDGES = graph()


def room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def internal(edges) -> dict[str, set[str]]:
    """Module -> the orl_cli modules it imports (a package's ``__init__`` as the package)."""
    out = {}
    for src, targets_ in edges.items():
        out[src] = {t for t, _ in targets_ if t in MODULES and t != src}
    return out


def cycles(adjacency: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, on, stack, found, counter = {}, {}, set(), [], [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in adjacency.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(adjacency):
        if v not in index:
            visit(v)
    return found


def test_the_checks_see_the_package():
    assert len(MODULES) > 60 and "orl_cli.cli.app" in MODULES
    assert ("orl_cli.world.worlds", None) not in EDGES["orl_cli.errors"]
    # a lazy import inside a function is seen
    assert "orl_cli.estimators" in internal(EDGES)["orl_cli.report.ordering"]


def test_no_import_cycle():
    assert cycles(internal(EDGES)) == []


def test_cycle_finder_finds_one():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_orl_cli_itself_holds_only_its_leaves():
    top = {p.stem for p in PACKAGE.glob("*.py")}
    assert top <= LEAVES, f"modules outside a room: {sorted(top - LEAVES)}"


def test_imports_point_down():
    upward = []
    for src, dsts in internal(EDGES).items():
        for dst in dsts:
            a, b = room(src), room(dst)
            if a == b or (src == "orl_cli" and dst == "orl_cli.version"):
                continue
            if a == "__init__" or RANK[a] >= RANK[b]:
                upward.append(f"{src} -> {dst}")
    assert upward == [], "imports that point up or sideways:\n" + "\n".join(sorted(upward))


def test_no_private_name_across_rooms():
    leaks = [
        f"{src} takes {name} from {dst}"
        for src, targets_ in EDGES.items()
        for dst, name in targets_
        if name and name.startswith("_") and not name.startswith("__")
        if dst.startswith("orl_cli") and room(dst) != room(src)
    ]
    assert leaks == []


@pytest.mark.parametrize("package", sorted(ONLY_IN))
def test_third_party_packages_stay_in_their_room(package):
    allowed = ONLY_IN[package]
    outside = sorted(
        src
        for src, targets_ in EDGES.items()
        if any(t.split(".")[0] == package for t, _ in targets_)
        if not (src == allowed or src.startswith(allowed + "."))
    )
    assert outside == []


def test_the_root_package_lifts_the_public_names_lazily():
    code = (
        "import sys, orl_cli\n"
        "assert 'orl_cli.estimators' not in sys.modules and 'numpy' not in sys.modules\n"
        "w = orl_cli.load_world()\n"
        "ds = orl_cli.sample_dataset(w, 40, seed=0)\n"
        "from orl_cli.estimators import ComponentModel\n"
        "assert orl_cli.ComponentModel is ComponentModel\n"
        "print(sorted(n for n in orl_cli.__all__ if getattr(orl_cli, n, None) is None))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"


def test_import_linter_contracts_hold():
    from importlinter.cli import lint_imports

    config = str(PACKAGE.parent / "pyproject.toml")
    assert lint_imports(config_filename=config, no_cache=True, no_logo=True) == 0


def test_every_import_inside_the_package_finds_its_name():
    """Imports inside functions run only when called: each must name what its module has."""
    import importlib

    missing = []
    for src, targets_ in EDGES.items():
        for dst, name in targets_:
            if not dst.startswith("orl_cli"):
                continue
            module = importlib.import_module(dst)
            if name is not None and name != "*" and not hasattr(module, name):
                missing.append(f"{src}: {dst} has no {name}")
    assert missing == []
