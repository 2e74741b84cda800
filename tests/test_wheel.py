"""The install works anywhere: a wheel built from this tree, installed into a clean venv, gives
a working `sitl` outside the checkout, with the presets, the PX4 parameter tables, the firmware
parameter files and the scenario library in it (docs/install.md §1-§4).

The wheel is built with `pip wheel --no-deps` (pip is in every venv and runs the same PEP 517
build with the [build-system] requirement in an isolated env as `python -m build` would, without
one more test dependency) from a copy of the tree, so no build/ or *.egg-info is left in the
repository. The venv is made by the Python in SITL_WHEEL_PYTHON (default: this interpreter, the
3.11 of the suite), without system site packages; its dependencies come from the package
registry or pip's cache. One venv serves every check (the install dominates the time).

The last tests need no install: the library lookup itself, in the checkout.
"""

from __future__ import annotations

import io
import os
import re
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from email.parser import Parser
from pathlib import Path

import pytest

from mavsdk_e2e_support import free_udp_ports
from scenarios.library import library_dir, library_entries, library_files, library_names
from scenarios.schema import ScenarioError, load_scenario
from sitl import jit
from sitl_cli.scenario_cli import list_cli

ROOT = Path(__file__).resolve().parents[1]
PIP_TIMEOUT_S = 900  # a cold cache downloads the dependencies (about 40 MB)
CLI_TIMEOUT_S = 120
# the first test that needs the venv also waits for the build and the install
SLOW = pytest.mark.timeout(2 * PIP_TIMEOUT_S + 3 * CLI_TIMEOUT_S)
SHORT_SCENARIO = "takeoff_land"  # the shortest flight of the library (23 s simulated, ~1.5 s)
# the files the product reads at run time, as globs relative to the repository root
RUNTIME_DATA = (
    "sitl/airframes/*.toml",
    "firmware_bridge/*.tsv",
    "firmware_bridge/airframes/*",
    "scenarios/*.toml",
    "scenarios/*.plan",
    "scenarios/README.md",
)
# not copied into the build tree: caches, earlier builds, local state, and what the wheel leaves out
_SKIP_TOP = {".git", ".venv", "build", "dist", "logs", "state", "tests"}


def _ignore(folder: str, names: list[str]) -> set[str]:
    top = _SKIP_TOP if Path(folder) == ROOT else set()
    return {n for n in names if n in top or n == "__pycache__" or n.endswith((".egg-info", "_cache"))}


@dataclass(frozen=True)
class Installed:
    wheel: Path
    bin: Path  # the venv's bin/
    cwd: Path  # an empty folder outside the checkout
    build_log: str
    install_log: str

    def sitl(self, *args: str, timeout: float = CLI_TIMEOUT_S) -> subprocess.CompletedProcess[str]:
        return _run([str(self.bin / "sitl"), *args], self.cwd, timeout)


def _env() -> dict[str, str]:
    """The environment less anything that would put the checkout or another venv on sys.path.
    Bytecode may be written: the venv is installed --no-compile (15 s less) and is in tmp, so the
    first command compiles what it imports and the others reuse it."""
    drop = ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME", "PYTHONDONTWRITEBYTECODE")
    return {k: v for k, v in os.environ.items() if k not in drop}


def _run(cmd: list[str], cwd: Path, timeout: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        cmd, cwd=cwd, env=_env(), stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=timeout
    )


def _ok(p: subprocess.CompletedProcess[str]) -> str:
    assert p.returncode == 0, f"{p.args}: exit {p.returncode}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return p.stdout + p.stderr


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Installed]:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=_ignore)
    # an absolute path: a bare word would be taken for a package name on the registry
    build_log = _ok(
        _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(tmp / "dist"), str(src)], tmp, PIP_TIMEOUT_S)
    )
    (wheel,) = (tmp / "dist").glob("mavlink_sitl_quad-*.whl")
    python = os.environ.get("SITL_WHEEL_PYTHON", sys.executable)
    # without its own pip (ensurepip takes 4 s): this pip installs into it (--python)
    _ok(_run([python, "-m", "venv", "--without-pip", str(tmp / "venv")], tmp, CLI_TIMEOUT_S))
    bin_ = tmp / "venv" / "bin"
    pip = [sys.executable, "-m", "pip", "--python", str(bin_ / "python"), "install", "--no-compile", str(wheel)]
    install_log = _ok(_run(pip, tmp, PIP_TIMEOUT_S))
    cwd = tmp / "elsewhere"
    cwd.mkdir()
    yield Installed(wheel, bin_, cwd, build_log, install_log)
    shutil.rmtree(tmp, ignore_errors=True)  # the venv is about 380 MB; pytest would keep three


def _metadata(wheel: Path) -> tuple[list[str], dict[str, list[str]]]:
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        (meta,) = [n for n in names if n.endswith(".dist-info/METADATA")]
        msg = Parser().parse(io.StringIO(z.read(meta).decode("utf-8")), headersonly=True)
    fields: dict[str, list[str]] = {}
    for key, value in msg.items():
        fields.setdefault(key, []).append(value)
    return names, fields


@SLOW
def test_wheel_metadata_and_data(installed: Installed) -> None:
    """SPDX license with its file, Python 3.11 to 3.13, every run-time data file; no tests; and
    neither the build nor the install warned of a deprecation (the old `license = {text}` did)."""
    names, meta = _metadata(installed.wheel)
    assert meta["License-Expression"] == ["MIT"]
    assert meta["License-File"] == ["LICENSE"]
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert meta["Requires-Python"] == [">=3.11"]
    for minor in (11, 12, 13):
        assert f"Programming Language :: Python :: 3.{minor}" in meta["Classifier"]
    for pattern in RUNTIME_DATA:
        files = sorted(p.relative_to(ROOT).as_posix() for p in ROOT.glob(pattern) if p.is_file())
        assert files, pattern
        missing = [f for f in files if f not in names]
        assert not missing, f"not in the wheel: {missing}"
    assert not [n for n in names if n.startswith("tests/")]
    # our own build: no deprecation at all; the install (other packages' too): none about ours
    assert not re.search(r"deprecat", installed.build_log, re.IGNORECASE), installed.build_log
    ours = re.compile(r"^.*deprecat.*(licen|mavlink.sitl.quad).*$", re.IGNORECASE | re.MULTILINE)
    assert not ours.search(installed.install_log), installed.install_log


@SLOW
def test_sitl_runs_outside_checkout(installed: Installed) -> None:
    """The installed packages (not the checkout) serve `sitl --help`, `sitl airframe list` (the
    presets) and a 5 s `sitl run` on free ports."""
    show = "import sys, sitl; print(sitl.__file__, *sys.version_info[:2])"
    where = _ok(_run([str(installed.bin / "python"), "-c", show], installed.cwd, 60)).split()
    assert where[0].startswith(str(installed.bin.parent)), where  # not the checkout
    assert where[0].endswith(f"/lib/python{where[1]}.{where[2]}/site-packages/sitl/__init__.py"), where
    print(f"installed for Python {where[1]}.{where[2]}: {where[0]}")  # SITL_WHEEL_PYTHON's, for -s
    assert "scenario" in _ok(installed.sitl("--help"))
    listing = _ok(installed.sitl("airframe", "list"))
    for preset in ("x500", "seed_plus", "hex_x", "cf2"):
        assert re.search(rf"^{preset}\s", listing, re.MULTILINE), listing
    gcs, api = free_udp_ports(2)
    out = _ok(
        installed.sitl(
            "run",
            "--duration",
            "5",
            "--speed",
            "max",
            "--bind-ports",
            "0",
            "--gcs",
            f"127.0.0.1:{gcs}",
            "--api",
            f"127.0.0.1:{api}",
        )  # fmt: skip
    )
    assert "stopped at t = 5.0 s" in out, out
    assert not list(installed.cwd.iterdir()), "sitl run wrote into its cwd"
    if jit.ENABLED:  # the install's first start compiles (the cache is kept by source path), once, and says so
        compiled = r"^compiled the hot path in [\d.]+ s \(\d+ functions(, in 2 processes)?; cached in"
        said = re.findall(compiled, out, re.M)
        assert len(said) == 1, out
        assert (said[0] != "") == (len(os.sched_getaffinity(0)) >= 2), out  # two cores: two processes


@SLOW
def test_scenario_library_outside_checkout(installed: Installed) -> None:
    """`sitl scenario list` lists the shipped scenarios from the venv; `scenario run --library
    NAME` flies one (exit 0); an unknown name is exit 2 naming the known ones."""
    listing = _ok(installed.sitl("scenario", "list"))
    for name in library_names():
        assert re.search(rf"^{name}\s+\S+\s+\d+\s.*{name}\.toml$", listing, re.MULTILINE), (name, listing)
    assert "site-packages" in listing and str(ROOT) not in listing
    out = _ok(installed.sitl("scenario", "run", "--library", SHORT_SCENARIO))
    assert re.search(rf"^PASS {SHORT_SCENARIO} \(.*site-packages/scenarios/{SHORT_SCENARIO}\.toml\)", out, re.M), out
    assert "1 passed, 0 failed" in out
    bad = installed.sitl("scenario", "run", "--library", "no_such_scenario")
    assert bad.returncode == 2 and "'no_such_scenario'" in bad.stderr and SHORT_SCENARIO in bad.stderr, bad


# ---- the library lookup in the checkout (no install)
def test_library_names_are_the_metadata_names() -> None:
    assert library_dir() == (ROOT / "scenarios").resolve()
    assert len(library_names()) >= 10
    for path in library_files():
        assert load_scenario(path).name == path.stem, path


def test_library_files_by_name_in_order() -> None:
    assert [p.stem for p in library_files(["takeoff_land", "hover"])] == ["takeoff_land", "hover"]
    with pytest.raises(ScenarioError, match=r"'nope'.*known: .*hover"):
        library_files(["hover", "nope"])


def test_scenario_list_shows_each_entry() -> None:
    out = io.StringIO()
    assert list_cli(out) == 0
    text = out.getvalue()
    for e in library_entries():
        assert re.search(rf"^{e.name}\s+{e.airframe}\s+{e.rotors}\s.*{re.escape(str(e.path))}$", text, re.M), e
    assert any(e.rotors == 6 for e in library_entries())  # hexa_motor_failure: rotors from its airframe
