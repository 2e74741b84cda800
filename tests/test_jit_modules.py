"""`sitl compile` loads every compiled module, and its list names every module that compiles."""

import re
import subprocess
import sys
from pathlib import Path

from sitl_runtime.compiled import MODULES

ROOT = Path(__file__).resolve().parents[1]


def test_the_module_list_names_every_module_with_a_compiled_function():
    found = set()
    for pkg in ("sitl", "firmware_bridge", "sitl_runtime", "scenarios"):
        for path in (ROOT / pkg).rglob("*.py"):
            if re.search(r"^@jit\(", path.read_text(), re.MULTILINE):
                found.add(".".join(path.relative_to(ROOT).with_suffix("").parts))
    assert found == set(MODULES)


def test_sitl_compile_says_what_it_loaded():
    out = subprocess.run(
        [sys.executable, "-m", "sitl_cli.main", "compile"], capture_output=True, text=True, timeout=300, cwd=ROOT
    )
    assert out.returncode == 0, out.stderr
    assert re.search(r"loaded from the cache in [\d.]+ s|compiled the hot path in [\d.]+ s", out.stdout), out.stdout
