"""`sitl scenario run PATH... [--airframe NAME|FILE] [--report DIR] [--check-determinism] [--jobs N] [--speed X]`.

`sitl scenario run --library [NAME ...]` flies the shipped scenarios (all, or those named) and
`sitl scenario list` lists them, from any cwd (scenarios/library.py, docs/install.md §3).

Live progress while flying, one result line per scenario as it finishes, then a summary
table in file order; exit 1 if any scenario fails (a step, a crash, an expectation, or
determinism when asked), 2 if a file is refused. --jobs N flies N at once in worker
processes. With --report DIR: DIR/<name>/trace.csv (10 Hz truth), the vehicle's .tlog and
50 Hz truth CSV, the plots (track, altitude, attitude, speed, setpoints .png),
DIR/junit.xml for the whole run (one testcase per scenario), and DIR/index.html, one page
that ties them together (docs/reports.md §1).

--airframe flies every scenario on that airframe instead of its [vehicle] airframe. A
scenario that declares the airframe out of scope ([metadata.not_for], by name or rotor
count), or that fails a motor the airframe does not have, is not flown: it is reported as
skipped with its reason (the result line, the table, and <skipped message=...> in the
JUnit), and does not fail the run. Every airframe is loaded and checked (with the PX4
parameters it implies) before anything flies.
"""

from __future__ import annotations

import logging
import sys
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported lazily at run time (sitl's other commands do not load the scenarios)
    from scenarios.schema import Scenario


@dataclass(frozen=True)
class Planned:
    """One scenario as it will be flown: on which airframe, or why not (skip)."""

    scenario: Scenario  # the airframe override applied
    airframe: str  # the airframe's name
    skip: str | None = None


def _import_scenarios():
    from scenarios import runner, schema

    return schema, runner


def library_paths(names: list[str]) -> list[str]:
    """`--library [NAME ...]`: the shipped scenarios' files, all or those named (ScenarioError, a
    ValueError, naming the known ones for an unknown name; `sitl` exits 2)."""
    from scenarios.library import library_files

    return [str(p) for p in library_files(names)]


def list_cli(out=None) -> int:
    """`sitl scenario list`: the shipped scenarios, one line each (name, airframe, rotors, the
    first sentence of the description, the file), from any cwd (scenarios/library.py)."""
    from scenarios.library import library_dir, library_entries

    out = sys.stdout if out is None else out
    entries = library_entries()
    print(f"scenario library: {library_dir()} ({len(entries)} scenarios)", file=out)
    width = max(len("name"), *(len(e.name) for e in entries))
    aw = max(len("airframe"), *(len(e.airframe) for e in entries))
    print(f"{'name':<{width}}  {'airframe':<{aw}}  rotors  {'description':<{_DESC_W}}  file", file=out)
    for e in entries:
        print(
            f"{e.name:<{width}}  {e.airframe:<{aw}}  {e.rotors:>6}  {_one_line(e.description):<{_DESC_W}}  {e.path}",
            file=out,
        )
    print("fly them: sitl scenario run --library [NAME ...]", file=out)
    return 0


_DESC_W = 60  # characters of description in `scenario list`


def _one_line(text: str) -> str:
    """The first sentence of a description, cut to _DESC_W characters."""
    first = text.split(". ")[0].rstrip(".")
    return first if len(first) <= _DESC_W else first[: _DESC_W - 3].rsplit(" ", 1)[0].rstrip(",;:") + "..."


def expand(paths: list[str]) -> list[Path]:
    out: list[Path] = []
    for p in map(Path, paths):
        out.extend(sorted(p.glob("*.toml")) if p.is_dir() else [p])
    return out


def plan(scenarios: list, airframe: str | None = None) -> list[Planned]:
    """Each scenario with its airframe (the override if given) and its skip reason, if any.

    Raises ScenarioError (nothing flies) for an airframe that cannot be loaded, a [px4] override
    PX4 would refuse, or a scenario whose own airframe lacks a motor it fails."""
    schema, _ = _import_scenarios()
    af = None
    if airframe is not None:
        path = Path(airframe)
        if path.suffix == ".toml" or path.exists():
            airframe = str(path.resolve())  # worker processes and report files see the same file
        af = schema.load_airframe(airframe, "--airframe")
    out = []
    for sc in scenarios:
        if af is None:
            own = schema.check_airframe(sc)
            out.append(Planned(sc, own.name, schema.not_applicable(sc, own)))
            continue
        sc = schema.with_airframe(sc, airframe)
        skip = schema.not_applicable(sc, af)
        missing = schema.missing_motor(sc, af)
        if skip is None and missing is not None:
            skip = f"not for {af.name}: {missing}"
        out.append(Planned(sc, af.name, skip))
    return out


def write_junit(
    path: Path, results: list, determinism: dict[str, tuple[bool, str]] | None = None, airframe: str | None = None
) -> None:
    """One <testcase> per result; a skipped one has <skipped message=reason>. With an airframe
    override the suite is 'scenarios on NAME' and the classname 'scenarios.NAME', so the
    reports of one library on several airframes can be merged."""
    determinism = determinism or {}
    classname = "scenarios" if airframe is None else f"scenarios.{airframe}"
    suite = ET.Element(
        "testsuite",
        name="scenarios" if airframe is None else f"scenarios on {airframe}",
        tests=str(len(results)),
        failures=str(sum(1 for r in results if _failed(r, determinism))),
        errors="0",
        skipped=str(sum(1 for r in results if getattr(r, "skipped", ""))),
        time=f"{sum(r.wall_time_s for r in results):.3f}",
    )
    for r in results:
        case = ET.SubElement(
            suite, "testcase", classname=classname, name=r.name, time=f"{r.wall_time_s:.3f}", file=str(r.source)
        )
        if getattr(r, "skipped", ""):
            ET.SubElement(case, "skipped", message=r.skipped)
            continue
        failures = list(r.failures)
        ok_det = determinism.get(r.name)
        if ok_det is not None and not ok_det[0]:
            failures.append(f"determinism: {ok_det[1]}")
        if failures:
            f = ET.SubElement(case, "failure", message=failures[0])
            f.text = "\n".join(failures)
        out = [f"simulated {r.sim_time_s:.1f} s in {r.wall_time_s:.1f} s", f"modes: {' > '.join(r.modes)}"]
        out += [f"{'PASS' if c.passed else 'FAIL'} {c.expectation}: {c.detail}" for c in r.checks]
        ET.SubElement(case, "system-out").text = "\n".join(out)
    ET.ElementTree(suite).write(path, encoding="utf-8", xml_declaration=True)


def _passed(r, determinism) -> bool:
    d = determinism.get(r.name)
    return r.passed and (d is None or d[0])


def _failed(r, determinism) -> bool:
    return not getattr(r, "skipped", "") and not _passed(r, determinism)


def run_cli(
    paths: list[str],
    report: Path | None = None,
    check_determinism: bool = False,
    out=None,
    jobs: int = 1,
    speed: float | None = None,
    airframe: str | None = None,
) -> int:
    out = sys.stdout if out is None else out
    report = Path(report) if report is not None else None
    logging.getLogger().setLevel(logging.WARNING)  # the vehicles' INFO log is in their STATUSTEXTs and .tlog
    schema, _ = _import_scenarios()
    from .scenario_jobs import fly_all
    from .scenario_progress import ProgressDisplay

    files = expand(paths)
    if not files:
        print("sitl: error: no scenario files given (PATH ..., or --library for the shipped ones)", file=sys.stderr)
        return 2
    try:  # every file and airframe is checked before anything flies
        planned = plan([schema.load_scenario(f) for f in files], airframe)
    except schema.ScenarioError as e:
        print(f"sitl: error: {e}", file=sys.stderr)
        return 2
    from scenarios.runner import skipped_result

    from .scenario_jobs import Outcome

    t0 = time.perf_counter()
    if airframe is not None:
        shown = planned[0].airframe if planned[0].airframe == airframe else f"{planned[0].airframe} ({airframe})"
        print(f"airframe: {shown} for every scenario", file=out)
    fly = [i for i, p in enumerate(planned) if p.skip is None]
    outcomes: list = [None] * len(planned)
    for i, p in enumerate(planned):
        if p.skip is not None:
            outcomes[i] = Outcome(skipped_result(p.scenario, p.skip, p.airframe))
            print(f"SKIP {p.scenario.name} ({p.scenario.source}): {p.skip}", file=out)
    display = ProgressDisplay(out, [planned[i].scenario.name for i in fly])
    try:
        flown = (
            fly_all(
                [planned[i].scenario for i in fly],
                jobs=jobs,
                report=report,
                speed=speed,
                check_determinism=check_determinism,
                on_event=display.event,
                on_done=lambda i, o: display.done(i, _result_lines(o)),
            )
            if fly
            else []
        )
    finally:
        display.close()
    for i, o in zip(fly, flown):
        outcomes[i] = o
    results = [o.result for o in outcomes]
    det = {o.result.name: o.determinism for o in outcomes if o.determinism is not None}
    wall_s = time.perf_counter() - t0
    _summary(results, det, check_determinism, wall_s, out, [p.airframe for p in planned])
    failed = sum(1 for r in results if _failed(r, det))
    if report is not None:
        from scenarios.report_html import run_page, write_page

        report.mkdir(parents=True, exist_ok=True)
        write_junit(report / "junit.xml", results, det, planned[0].airframe if airframe is not None else None)
        page = run_page(
            results,
            report,
            determinism=det,
            check_determinism=check_determinism,
            airframes=[p.airframe for p in planned],
            notes={o.result.name: o.notes for o in outcomes if o.notes},
            wall_s=wall_s,
            title="Scenario report" if airframe is None else f"Scenario report on {planned[0].airframe}",
        )
        index = write_page(report / "index.html", page)
        print(f"report: {report} (open {index})", file=out)
    return 1 if failed else 0


def _result_lines(o) -> list[str]:
    r, d = o.result, o.determinism
    ok = r.passed and (d is None or d[0])
    lines = [
        f"{'PASS' if ok else 'FAIL'} {r.name} ({r.source}): {r.sim_time_s:.1f} s simulated in {r.wall_time_s:.1f} s"
    ]
    lines += [f"    {line}" for line in r.failures + ([f"determinism: {d[1]}"] if d and not d[0] else [])]
    return lines + [f"    note: {n}" for n in o.notes]


def _summary(
    results: list, det: dict, check_determinism: bool, wall_s: float, out, airframes: list[str] | None = None
) -> None:
    airframes = airframes or [getattr(r, "airframe", "") for r in results]
    width = max(len("scenario"), *(len(r.name) for r in results))
    aw = max(len("airframe"), *(len(a) for a in airframes))
    print("", file=out)
    print(
        f"{'scenario':<{width}}  {'airframe':<{aw}}  result  checks  sim s   wall s"
        + ("  determinism" if check_determinism else ""),
        file=out,
    )
    for r, af in zip(results, airframes):
        if getattr(r, "skipped", ""):
            print(
                f"{r.name:<{width}}  {af:<{aw}}  {'skip':<6}  {'-':>2} {'':<3}  {'-':>6}  {'-':>6}  {r.skipped}",
                file=out,
            )
            continue
        passed = sum(c.passed for c in r.checks)
        d = ("  " + ("identical" if det[r.name][0] else "DIFFERENT")) if r.name in det else ""
        print(
            f"{r.name:<{width}}  {af:<{aw}}  {'pass' if _passed(r, det) else 'FAIL':<6}  "
            f"{passed:>2}/{len(r.checks):<3}  {r.sim_time_s:6.1f}  {r.wall_time_s:6.1f}{d}",
            file=out,
        )
    failed = sum(1 for r in results if _failed(r, det))
    skipped = sum(1 for r in results if getattr(r, "skipped", ""))
    print(
        f"{len(results) - failed - skipped} passed, {failed} failed"
        + (f", {skipped} skipped" if skipped else "")
        + f" in {wall_s:.1f} s",
        file=out,
    )
