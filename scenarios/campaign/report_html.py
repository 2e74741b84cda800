"""The report's index.html for `sitl scenario sweep --report DIR` (docs/reports.md §2).

Pure: from the Campaign, its rows (as read back from rows.csv: all cells strings), the plot
files and the kept logs to one HTML string, in the style of the run's page
(scenarios/report_html.py): inline CSS, no script, relative links, everything escaped.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from ..report_html import esc, figures, link, page, rel_url, table, verdict
from .grid import Campaign, Flight
from .rows import pass_rates
from .spec import fmt

MAX_FAILED = 200  # failed flights listed; the rest are in rows.csv


def _definition(c: Campaign) -> str:
    rows = []
    for a in c.axes:
        kind = "per flight" if a.per_flight else ("seed" if a.key == "metadata.seed" else "grid")
        shown = a.spec if a.per_flight else ", ".join(fmt(v) for v in a.values)
        rows.append(f'<tr><td class="detail">{esc(a.key)}</td><td>{esc(kind)}</td><td class="detail">{esc(shown)}</td>')
    out = table(["key", "varied", "values"], [r + "</tr>" for r in rows]) if rows else ""
    return out + (
        f'<p class="meta">{c.runs} run{"" if c.runs == 1 else "s"} per grid point, seed base '
        f"<code>{c.seed_base}</code>, scenario sha256 <code>{esc(c.scenario_sha256[:12])}</code></p>"
    )


def _rates(c: Campaign, rows: list[dict[str, str]]) -> str:
    keys = [a.key for a in c.grid_axes]
    out = []
    for values, n, p in pass_rates(c, rows):
        word = "PASS" if p == n else "FAIL"
        cells = "".join(f'<td class="detail">{esc(v)}</td>' for v in values)
        out.append(
            f'<tr class="{word}">{cells}<td class="num">{n}</td><td class="num">{p}</td>'
            f'<td class="num">{100 * p / n:.0f}%</td></tr>'
        )
    return table([*keys, "flights", "passed", "rate"], out, "summary") if out else "<p>No rows yet.</p>"


def _failures(c: Campaign, row: dict[str, str]) -> list[str]:
    out = [row["reason"]] if row.get("reason") else []
    for name in c.expectations:
        if row.get(name) == "0":
            out.append(f"{name}: {row.get(f'{name}.detail', '')}")
    return out


def _log_links(files: Sequence[Path], report_dir: Path) -> str:
    links = []
    for f in files:
        url = rel_url(f, report_dir)
        if url is not None:
            name = Path(f).name
            text = "tlog" if name.endswith(".tlog") else "truth CSV" if name.endswith("-truth.csv") else name
            links.append(f'<a href="{esc(url)}" title="{esc(name)}">{esc(text)}</a>')
    return " ".join(links)


def campaign_page(
    c: Campaign,
    rows: list[dict[str, str]],
    report_dir: str | Path,
    *,
    plots: Sequence[Path] = (),
    not_flown: Sequence[tuple[Flight, str]] = (),
    logs: Mapping[str, Sequence[Path]] | None = None,
    wall_s: float | None = None,
) -> str:
    """index.html of a campaign report: the definition, pass rates per grid point, links to
    rows.csv and campaign.json, the plots, the failed flights with what failed, the flights
    not flown, and the kept logs (logs: row id -> its files under report_dir)."""
    report_dir = Path(report_dir)
    logs = logs or {}
    passed = sum(r.get("passed") == "1" for r in rows)
    failed_rows = [r for r in rows if r.get("passed") != "1"]
    title = f"Campaign {c.file.name}"
    totals = (
        f"{len(c.flights)} flights defined, {len(rows)} in the report: {passed} passed, "
        f"{len(failed_rows)} failed, {len(not_flown)} not flown" + (f"; {wall_s:.1f} s" if wall_s is not None else "")
    )
    word = "FAIL" if failed_rows or not_flown else "PASS"
    body = [
        f"<h1>{esc(title)} {verdict(word)}</h1>",
        f'<p class="sub">scenario <code>{esc(c.file)}</code> · {link("rows.csv", "rows.csv")} · '
        f"{link('campaign.json', 'campaign.json')}</p>",
        f'<p class="totals">{esc(totals)}</p>',
        "<h2>Pass rate per grid point</h2>",
        _rates(c, rows),
        "<h3>Varied keys</h3>",
        _definition(c),
    ]
    shown = [(url, Path(p).stem) for p in plots if (url := rel_url(p, report_dir)) is not None]
    if shown:
        body += ["<h2>Plots</h2>", figures(shown)]
    if failed_rows:
        keys = c.value_keys
        out = []
        for r in failed_rows[:MAX_FAILED]:
            cells = "".join(f'<td class="detail">{esc(r.get(k, ""))}</td>' for k in keys)
            why = "<br>".join(esc(x) for x in _failures(c, r)) or "-"
            files = _log_links(logs.get(r["row_id"], ()), report_dir)
            out.append(
                f'<tr class="FAIL"><td class="detail">{esc(r["row_id"])}</td>{cells}'
                f'<td class="num">{esc(r.get("seed", ""))}</td><td class="detail">{why}</td>'
                + (f"<td>{files}</td>" if logs else "")
                + "</tr>"
            )
        more = len(failed_rows) - len(out)
        body += [
            f"<h2>Failed flights ({len(failed_rows)})</h2>",
            table(["flight", *keys, "seed", "failures", *(["logs"] if logs else [])], out),
            f"<p>... {more} more in rows.csv</p>" if more else "",
        ]
    if not_flown:
        out = [
            f'<tr class="FAIL"><td class="detail">{esc(f.row_id)}</td><td class="detail">{esc(why)}</td></tr>'
            for f, why in not_flown
        ]
        body += [f"<h2>Not flown ({len(not_flown)})</h2>", table(["flight", "why"], out)]
    if logs:
        out = []
        for r in rows:
            files = _log_links(logs.get(r["row_id"], ()), report_dir)
            if files:
                w = "PASS" if r.get("passed") == "1" else "FAIL"
                out.append(f'<tr class="{w}"><td>{verdict(w)}</td><td class="detail">{esc(r["row_id"])}</td>')
                out[-1] += f"<td>{files}</td></tr>"
        kept = table(["", "flight", "files"], out)
        body.append(f"<details><summary>Kept logs of {len(out)} flights</summary>{kept}</details>")
    return page(title, "\n".join(b for b in body if b))


def kept_logs(folder: Path) -> dict[str, list[Path]]:
    """row id -> its files under `folder` (the report's logs/), for campaign_page."""
    if not folder.is_dir():
        return {}
    return {d.name: sorted(p for p in d.rglob("*") if p.is_file()) for d in sorted(folder.iterdir()) if d.is_dir()}
