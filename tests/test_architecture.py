"""The folder tree is the architecture: the physics never speaks MAVLink, the layers import
only downwards (sitl < firmware_bridge < sitl_runtime < scenarios < sitl_pytest < sitl_cli) and nothing but
the command line imports the command line."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FORBIDDEN_IN_SITL = ("firmware_bridge", "sitl_cli", "pymavlink", "mavsdk", "scenarios")
LAYERS = (
    "sitl",
    "firmware_bridge",
    "sitl_runtime",
    "scenarios",
    "sitl_pytest",
    "sitl_cli",
)  # each may import those before it


def _type_checking_only(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and (
        (isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING")
        or (isinstance(node.test, ast.Attribute) and node.test.attr == "TYPE_CHECKING")
    )


def imported_modules(path: Path, *, runtime_only: bool = False):
    """Every absolute import in the file, at any depth (lazy imports in functions too);
    runtime_only leaves out `if TYPE_CHECKING:` blocks (annotations, never run)."""
    todo: list[ast.AST] = [ast.parse(path.read_text(), str(path))]
    while todo:
        node = todo.pop()
        if runtime_only and _type_checking_only(node):
            todo.extend(getattr(node, "orelse", []))
            continue
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module
        todo.extend(ast.iter_child_nodes(node))


def _package_imports(runtime_only: bool = True) -> dict[str, set[tuple[str, str]]]:
    """package -> {(file, imported top-level package)} for the packages of LAYERS."""
    out: dict[str, set[tuple[str, str]]] = {}
    for pkg in LAYERS:
        files = sorted((ROOT / pkg).rglob("*.py"))
        assert files, pkg
        out[pkg] = {
            (f.relative_to(ROOT).as_posix(), m.split(".")[0])
            for f in files
            for m in imported_modules(f, runtime_only=runtime_only)
        }
    return out


def test_sitl_never_imports_the_protocol_side():
    files = sorted((ROOT / "sitl").rglob("*.py"))
    assert files
    bad = [
        (f.relative_to(ROOT).as_posix(), m)
        for f in files
        for m in imported_modules(f)
        if m.split(".")[0] in FORBIDDEN_IN_SITL
    ]
    assert not bad, f"sitl/ must not import the protocol side: {bad}"


def test_no_package_but_the_command_line_imports_it():
    bad = [
        (f, m)
        for pkg, imports in _package_imports(runtime_only=False).items()
        if pkg != "sitl_cli"
        for f, m in imports
        if m == "sitl_cli"
    ]
    assert not bad, f"only sitl_cli may import sitl_cli: {bad}"


def test_imports_run_only_down_the_layers():
    rank = {pkg: i for i, pkg in enumerate(LAYERS)}
    bad = sorted(
        (f, m) for pkg, imports in _package_imports().items() for f, m in imports if m in rank and rank[m] > rank[pkg]
    )
    assert not bad, f"imports that run back up {' < '.join(LAYERS)}: {bad}"


def test_no_import_circles_between_packages():
    graph = {pkg: {m for _, m in imports if m in LAYERS and m != pkg} for pkg, imports in _package_imports().items()}
    state: dict[str, int] = {}  # 1 on the path, 2 done

    def visit(pkg: str, path: list[str]) -> None:
        state[pkg] = 1
        for nxt in sorted(graph[pkg]):
            assert state.get(nxt) != 1, f"import circle: {' -> '.join(path + [pkg, nxt])}"
            if nxt not in state:
                visit(nxt, path + [pkg])
        state[pkg] = 2

    for pkg in LAYERS:
        if pkg not in state:
            visit(pkg, [])


def test_the_layer_test_can_fail(tmp_path):
    """An upward import is found, also inside a function; one under TYPE_CHECKING is not run."""
    f = tmp_path / "m.py"
    f.write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import sitl_cli\n"
        "def g():\n    from sitl_runtime.root import run\n"
    )
    assert set(imported_modules(f, runtime_only=True)) == {"typing", "sitl_runtime.root"}
    assert "sitl_cli" in set(imported_modules(f))


MAX_LINES = 600  # a file longer than this has more than one job: split it


def test_no_source_file_is_over_600_lines():
    files = [f for pkg in (*LAYERS, "tests", "benchmarks") for f in sorted((ROOT / pkg).rglob("*.py"))]
    assert len(files) > 100
    long = {f.relative_to(ROOT).as_posix(): n for f in files if (n := len(f.read_text().splitlines())) > MAX_LINES}
    assert not long, f"files over {MAX_LINES} lines: {long}"


def test_nothing_imports_the_pytest_plugin():
    """sitl_pytest is loaded by pytest (its pytest11 entry point), never by the product."""
    bad = [
        (f, m)
        for pkg, imports in _package_imports(runtime_only=False).items()
        if pkg != "sitl_pytest"
        for f, m in imports
        if m == "sitl_pytest"
    ]
    assert not bad, f"only pytest loads sitl_pytest: {bad}"
