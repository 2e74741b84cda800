"""`sitl scenario run PATH... [--report DIR] [--check-determinism] [--jobs N] [--speed X]`.

Live progress while flying, one result line per scenario as it finishes, then a summary
table in file order; exit 1 if any scenario fails (a step, a crash, an expectation, or
determinism when asked), 2 if a file is refused. --jobs N flies N at once in worker
processes. With --report DIR: DIR/<name>/trace.csv (10 Hz truth), the vehicle's .tlog and
50 Hz truth CSV, the plots (track, altitude, attitude, speed, setpoints .png), and
DIR/junit.xml for the whole run (one testcase per scenario).
"""

from __future__ import annotations

import logging
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path


def _import_scenarios():
    from scenarios import runner, schema
    return schema, runner


def expand(paths: list[str]) -> list[Path]:
    out: list[Path] = []
    for p in map(Path, paths):
        out.extend(sorted(p.glob("*.toml")) if p.is_dir() else [p])
    return out


def write_junit(path: Path, results: list, determinism: dict[str, tuple[bool, str]] | None = None) -> None:
    determinism = determinism or {}
    suite = ET.Element("testsuite", name="scenarios", tests=str(len(results)),
                       failures=str(sum(1 for r in results if not _passed(r, determinism))), errors="0",
                       time=f"{sum(r.wall_time_s for r in results):.3f}")
    for r in results:
        case = ET.SubElement(suite, "testcase", classname="scenarios", name=r.name, time=f"{r.wall_time_s:.3f}",
                             file=str(r.source))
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


def run_cli(paths: list[str], report: Path | None = None, check_determinism: bool = False,
            out=None, jobs: int = 1, speed: float | None = None) -> int:
    out = sys.stdout if out is None else out
    report = Path(report) if report is not None else None
    logging.getLogger().setLevel(logging.WARNING)  # the vehicles' INFO log is in their STATUSTEXTs and .tlog
    schema, _ = _import_scenarios()
    from .scenario_jobs import fly_all
    from .scenario_progress import ProgressDisplay
    files = expand(paths)
    if not files:
        print("sitl: error: no scenario files given", file=sys.stderr)
        return 2
    try:  # every file is checked before anything flies
        loaded = [schema.load_scenario(f) for f in files]
    except schema.ScenarioError as e:
        print(f"sitl: error: {e}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    display = ProgressDisplay(out, [sc.name for sc in loaded])
    try:
        outcomes = fly_all(loaded, jobs=jobs, report=report, speed=speed, check_determinism=check_determinism,
                           on_event=display.event, on_done=lambda i, o: display.done(i, _result_lines(o)))
    finally:
        display.close()
    results = [o.result for o in outcomes]
    det = {o.result.name: o.determinism for o in outcomes if o.determinism is not None}
    _summary(results, det, check_determinism, time.perf_counter() - t0, out)
    failed = sum(1 for r in results if not _passed(r, det))
    if report is not None:
        report.mkdir(parents=True, exist_ok=True)
        write_junit(report / "junit.xml", results, det)
        print(f"report: {report}", file=out)
    return 1 if failed else 0


def _result_lines(o) -> list[str]:
    r, d = o.result, o.determinism
    ok = r.passed and (d is None or d[0])
    lines = [f"{'PASS' if ok else 'FAIL'} {r.name} ({r.source}): {r.sim_time_s:.1f} s simulated "
             f"in {r.wall_time_s:.1f} s"]
    lines += [f"    {line}" for line in r.failures + ([f"determinism: {d[1]}"] if d and not d[0] else [])]
    return lines + [f"    note: {n}" for n in o.notes]


def _summary(results: list, det: dict, check_determinism: bool, wall_s: float, out) -> None:
    width = max(len("scenario"), *(len(r.name) for r in results))
    print("", file=out)
    print(f"{'scenario':<{width}}  result  checks  sim s   wall s" + ("  determinism" if check_determinism else ""),
          file=out)
    for r in results:
        passed = sum(c.passed for c in r.checks)
        d = ("  " + ("identical" if det[r.name][0] else "DIFFERENT")) if r.name in det else ""
        print(f"{r.name:<{width}}  {'pass' if _passed(r, det) else 'FAIL':<6}  {passed:>2}/{len(r.checks):<3}  "
              f"{r.sim_time_s:6.1f}  {r.wall_time_s:6.1f}{d}", file=out)
    failed = sum(1 for r in results if not _passed(r, det))
    print(f"{len(results) - failed} passed, {failed} failed in {wall_s:.1f} s", file=out)
