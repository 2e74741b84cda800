"""`sitl scenario sweep FILE --vary KEY=SPEC ... [--runs N] [--seed-base S] [--scheduler ADDR]
[--workers N] [--report DIR] [--keep-logs]`: a campaign on Dask (scenarios/README.md).

Exit 0 when every flight flew (whatever its verdict: the pass rates are the result), 1 when
some could not be flown (a rerun with the same report flies them), 2 when input is refused
(nothing is submitted then). With --report DIR: DIR/rows.csv, DIR/campaign.json, the
plots, and DIR/index.html tying them together (docs/reports.md §2).
"""

from __future__ import annotations

import logging
import sys
import time
from typing import Any, TextIO


def sweep_cli(args: Any, out: TextIO | None = None, err: TextIO | None = None) -> int:
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    from scenarios.campaign import CampaignError, build_campaign
    from scenarios.campaign.engine import dask_client, fly_campaign, quiet_dask
    from scenarios.campaign.rows import RowWriter, cell
    from scenarios.schema import ScenarioError

    quiet_dask()
    logging.getLogger().setLevel(logging.WARNING)  # the vehicles' INFO is in their STATUSTEXTs
    try:  # everything is checked before a cluster starts or a task is submitted
        if args.workers is not None and (args.workers < 1 or args.scheduler is not None):
            raise CampaignError("--workers: expected a number >= 1, and only without --scheduler")
        if args.keep_logs and args.report is None:
            raise CampaignError("--keep-logs: expected --report DIR to keep them in")
        c = build_campaign(args.file, args.vary, args.runs, args.seed_base)
        writer = RowWriter(args.report, c) if args.report is not None else None
    except (CampaignError, ScenarioError) as e:
        print(f"sitl: error: {e}", file=err)
        return 2
    rows: dict[str, dict] = dict(writer.done) if writer else {}
    todo = [f for f in c.flights if f.row_id not in rows]
    points = _points(c)
    seeds = len(c.flights) // points
    print(
        f"campaign {c.file.name}: {_n(points, 'grid point')} x {_n(seeds, 'seed')} = "
        f"{len(c.flights)} flights; {len(c.flights) - len(todo)} in the report already, {len(todo)} to fly",
        file=out,
    )
    errors: list = []
    t0 = time.perf_counter()
    try:
        if todo:
            with dask_client(args.scheduler, args.workers) as (client, info):
                print(f"{info.description} ready in {info.startup_s:.1f} s", file=out)
                bar = Bar(err)

                def on_row(row: dict) -> None:
                    if writer is None or writer.write(row):
                        rows[row["row_id"]] = {k: cell(v) for k, v in row.items()}

                errors = fly_campaign(
                    client, c, todo, on_row, bar.show, keep_logs=args.report / "logs" if args.keep_logs else None
                )
                bar.end()
    except KeyboardInterrupt:
        print("\ninterrupted" + ("; rerun the same command to fly the rest" if writer else ""), file=err)
        return 130
    finally:
        if writer is not None:
            writer.close()
    wall = time.perf_counter() - t0
    _table(c, list(rows.values()), out)
    for flight, why in errors:
        print(f"NOT FLOWN {flight.row_id}: {why}", file=err)
    passed = sum(r["passed"] == "1" for r in rows.values())
    print(
        f"{len(rows)} flights: {passed} passed, {len(rows) - passed} failed, {len(errors)} not flown; "
        f"{len(todo) - len(errors)} flown in {wall:.1f} s",
        file=out,
    )
    if args.report is not None and rows:
        from scenarios.campaign.plots import write_plots
        from scenarios.campaign.report_html import campaign_page, kept_logs
        from scenarios.campaign.rows import read_rows
        from scenarios.report_html import write_page

        all_rows = read_rows(args.report / "rows.csv")
        plots = write_plots(c, all_rows, args.report)
        logs = kept_logs(args.report / "logs")
        page = campaign_page(c, all_rows, args.report, plots=plots, not_flown=errors, logs=logs, wall_s=wall)
        index = write_page(args.report / "index.html", page)
        print(f"report: {args.report} (rows.csv, campaign.json, {len(plots)} plots; open {index})", file=out)
    return 1 if errors else 0


def _n(n: int, what: str) -> str:
    return f"{n} {what}{'' if n == 1 else 's'}"


def _points(c) -> int:
    n = 1
    for a in c.grid_axes:
        n *= len(a.values)
    return n


def _table(c, rows: list[dict], out: TextIO) -> None:
    """Pass rates per grid point."""
    from scenarios.campaign.rows import pass_rates

    keys = [a.key for a in c.grid_axes]
    stats = pass_rates(c, rows)
    if not stats:
        return
    widths = [max(len(k), *(len(v[i]) for v, _, _ in stats)) for i, k in enumerate(keys)]
    print("", file=out)
    print(
        "  ".join(f"{k:<{w}}" for k, w in zip(keys, widths)) + ("  " if keys else "") + "flights  passed  rate",
        file=out,
    )
    for values, n, p in stats:
        print(
            "  ".join(f"{v:<{w}}" for v, w in zip(values, widths))
            + ("  " if keys else "")
            + f"{n:>7}  {p:>6}  {100 * p / n:3.0f}%",
            file=out,
        )


class Bar:
    """done / pass / fail / not flown / running / ETA on one line (redrawn on a terminal,
    a line every 5 s otherwise)."""

    def __init__(self, stream: TextIO):
        self.stream = stream
        self.tty = getattr(stream, "isatty", lambda: False)()
        self.last = 0.0
        self.drawn = False
        self.line = ""

    def show(self, p) -> None:
        finished = p.done + p.errors
        width = 24
        fill = round(width * finished / p.total) if p.total else width
        eta = "?" if p.eta_s is None else f"{int(p.eta_s) // 60}:{int(p.eta_s) % 60:02d}"
        line = (
            f"[{'#' * fill}{'.' * (width - fill)}] {finished}/{p.total}  pass {p.passed}  fail {p.failed}"
            f"  not flown {p.errors}  running {p.running}  ETA {eta}"
        )
        if self.tty:
            self.stream.write("\r" + line + "\x1b[K")
            self.stream.flush()
            self.drawn = True
        elif line != self.line and (time.monotonic() - self.last >= 5.0 or finished == p.total):
            self.last, self.line = time.monotonic(), line
            print(line, file=self.stream)

    def end(self) -> None:
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
