"""The scenario library: the *.toml files shipped in this package, found from any cwd.

`sitl scenario list` and `sitl scenario run --library [NAME ...]` read them here, in a
checkout and in an installed wheel alike (the package data of pyproject.toml ships them with
survey.plan, which survey_plan.toml names relative to itself). A scenario's library name is
its file's stem, which is also its `metadata.name`. See docs/install.md §3.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from sitl.airframe import Airframe

from .schema import ScenarioError, load_scenario


@dataclass(frozen=True)
class LibraryEntry:
    """One shipped scenario as `sitl scenario list` shows it."""

    name: str
    description: str  # metadata.description, whole
    airframe: str  # [vehicle] airframe, a preset name
    rotors: int  # that airframe's rotor count
    path: Path


def library_dir() -> Path:
    """The folder of the shipped scenarios: this package's own folder. A real directory, not an
    importlib.resources Traversable, because the runner reads a .plan relative to its scenario
    file (pip installs wheels unpacked, so the package is always on disk)."""
    return Path(__file__).resolve().parent


def library_names() -> list[str]:
    """Every shipped scenario's name, sorted."""
    return sorted(p.stem for p in library_dir().glob("*.toml"))


def library_files(names: Iterable[str] = ()) -> list[Path]:
    """The files of the named scenarios in the order given, or of all of them (sorted by name)
    when none is named. ScenarioError (a ValueError) for an unknown name, listing the known ones,
    before anything is read."""
    names = list(names)
    known = library_names()
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ScenarioError(
            f"no scenario {', '.join(map(repr, unknown))} in the library ({library_dir()}); known: {', '.join(known)}"
        )
    return [library_dir() / f"{n}.toml" for n in (names or known)]


def library_entries() -> list[LibraryEntry]:
    """Every shipped scenario, read and checked as `scenario run` would (ScenarioError if one is
    bad), with its airframe's rotor count."""
    out = []
    rotors: dict[str, int] = {}
    for path in library_files():
        sc = load_scenario(path)
        ref = sc.vehicle.airframe
        if ref not in rotors:
            rotors[ref] = Airframe.load(ref).num_rotors
        out.append(LibraryEntry(sc.name, sc.metadata.description, ref, rotors[ref], path))
    return out
