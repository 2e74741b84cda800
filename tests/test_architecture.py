"""The folder tree is the architecture: the physics never speaks MAVLink."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FORBIDDEN_IN_SITL = ("firmware_bridge", "sitl_cli", "pymavlink", "mavsdk", "scenarios")


def imported_modules(path: Path):
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module


def test_sitl_never_imports_the_protocol_side():
    files = sorted((ROOT / "sitl").rglob("*.py"))
    assert files
    bad = [(f.relative_to(ROOT).as_posix(), m) for f in files for m in imported_modules(f)
           if m.split(".")[0] in FORBIDDEN_IN_SITL]
    assert not bad, f"sitl/ must not import the protocol side: {bad}"
