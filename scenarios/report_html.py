"""The report's index.html for `sitl scenario run --report DIR` (docs/reports.md §1).

Pure functions from the run's records (ScenarioResult, determinism verdicts) to one HTML
string: inline CSS, no script, no network resource, every text escaped, every link and
image relative to the report folder, so that a CI artifact browser serving the files one by
one shows the page with its plots. `page()` and the small helpers are shared with the
campaign's page (scenarios/campaign/report_html.py).
"""

from __future__ import annotations

import html
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from urllib.parse import quote

from .results import ScenarioResult

PLOT_ORDER = ("track", "altitude", "attitude", "speed", "setpoints")  # scenarios/plots.py's files
MAX_MESSAGES = 200  # STATUSTEXTs listed per scenario (the tlog has them all)

CSS = """
body{font:15px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;margin:0;
 color:#1b1f24;background:#f6f8fa}
main{max-width:1200px;margin:0 auto;padding:16px 24px 48px}
h1{font-size:24px;margin:8px 0 4px}h2{font-size:19px;margin:0 0 6px}h3{font-size:15px;margin:14px 0 6px}
a{color:#0550ae}
.sub{color:#57606a;margin:0 0 14px}
code,pre,.mono,td.num{font-family:ui-monospace,SFMono-Regular,Menlo,Consolas,"Liberation Mono",monospace;
 font-size:13px}
pre{background:#f6f8fa;border:1px solid #d0d7de;border-radius:4px;padding:8px;white-space:pre-wrap;
 word-break:break-word;margin:6px 0}
table{border-collapse:collapse;background:#fff;margin:6px 0 10px;max-width:100%}
th,td{border:1px solid #d0d7de;padding:4px 9px;text-align:left;vertical-align:top}
th{background:#eaeef2;font-weight:600;white-space:nowrap}
td.num{text-align:right;white-space:nowrap}
td.detail{font-family:ui-monospace,SFMono-Regular,Menlo,Consolas,"Liberation Mono",monospace;font-size:13px;
 word-break:break-word}
.v{display:inline-block;min-width:3.2em;text-align:center;font-weight:700;border-radius:3px;padding:0 6px;
 font-family:ui-monospace,SFMono-Regular,Menlo,Consolas,monospace;font-size:13px}
.v.PASS{background:#dafbe1;color:#116329}.v.FAIL{background:#ffebe9;color:#a40e26}
.v.SKIP{background:#fff8c5;color:#7d4e00}
tr.FAIL td{background:#fff8f7}tr.SKIP td{background:#fffdf0}
tr.FAIL td:first-child{border-left:4px solid #cf222e}tr.PASS td:first-child{border-left:4px solid #1a7f37}
tr.SKIP td:first-child{border-left:4px solid #bf8700}
section.card{background:#fff;border:1px solid #d0d7de;border-radius:6px;padding:12px 16px;margin:16px 0}
section.card.FAIL{border-left:6px solid #cf222e}section.card.PASS{border-left:6px solid #1a7f37}
section.card.SKIP{border-left:6px solid #bf8700}
.meta{color:#57606a;margin:0 0 6px}
.links a{margin-right:14px}
details{margin:6px 0}summary{cursor:pointer;color:#24292f}
.plots{display:grid;grid-template-columns:repeat(auto-fill,minmax(460px,1fr));gap:10px;margin-top:8px;align-items:start}
figure{margin:0;background:#fff;border:1px solid #d0d7de;border-radius:4px;padding:4px}
figure img{display:block;width:100%;height:auto}
figcaption{font-size:12px;color:#57606a;text-align:center}
.totals{font-weight:600;margin:4px 0 12px}
"""


# ---------------------------------------------------------------------------- shared helpers
def esc(value: object) -> str:
    """Any value as HTML text (quotes escaped too: safe in attributes)."""
    return html.escape(str(value), quote=True)


def rel_url(path: str | Path, base: str | Path) -> str | None:
    """The URL of `path` relative to the folder `base` (percent-encoded, '/'-separated);
    None when the file is outside it (a link that would not resolve in the artifact)."""
    r = os.path.relpath(os.path.abspath(path), os.path.abspath(base))
    parts = Path(r).parts
    if not parts or parts[0] == ".." or os.path.isabs(r):
        return None
    return "/".join(quote(p) for p in parts)


def link(url: str, text: str) -> str:
    return f'<a href="{esc(url)}">{esc(text)}</a>'


def verdict(word: str) -> str:
    """A coloured PASS / FAIL / SKIP badge (the word is the CSS class)."""
    return f'<span class="v {esc(word)}">{esc(word)}</span>'


def table(head: Sequence[str], rows: Iterable[str], cls: str = "") -> str:
    """rows: ready <tr>...</tr> strings; head: column titles (escaped here)."""
    attr = f' class="{esc(cls)}"' if cls else ""
    th = "".join(f"<th>{esc(h)}</th>" for h in head)
    return f"<table{attr}><thead><tr>{th}</tr></thead><tbody>{''.join(rows)}</tbody></table>"


def figures(items: Iterable[tuple[str, str]]) -> str:
    """One linked <img> per (url, caption), in a grid."""
    out = [
        f'<figure><a href="{esc(url)}"><img src="{esc(url)}" alt="{esc(cap)}"></a><figcaption>{esc(cap)}</figcaption>'
        "</figure>"
        for url, cap in items
    ]
    return f'<div class="plots">{"".join(out)}</div>' if out else ""


def page(title: str, body: str) -> str:
    """The whole document: one file, its style inline, nothing fetched."""
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{esc(title)}</title><style>{CSS}</style></head>\n"
        f"<body><main>\n{body}\n</main></body></html>\n"
    )


def anchor(name: str) -> str:
    """An id for a scenario's section (letters, digits, - _ only)."""
    return "s-" + "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)


# ---------------------------------------------------------------------------- the run's page
def _word(r: ScenarioResult, det: tuple[bool, str] | None) -> str:
    if r.skipped:
        return "SKIP"
    return "PASS" if r.passed and (det is None or det[0]) else "FAIL"


def _files(r: ScenarioResult, report_dir: Path) -> dict[str, list[tuple[str, str]]]:
    """The result's files by kind ('plot', 'tlog', 'truth', 'trace', 'other', 'earlier': logs of
    an earlier run into the same folder): (url, name)."""
    out: dict[str, list[tuple[str, str]]] = {k: [] for k in ("plot", "tlog", "truth", "trace", "other", "earlier")}
    for f in r.files:
        url = rel_url(f, report_dir)
        if url is None:
            continue
        name = Path(f).name
        if name.endswith(".png"):
            kind = "plot"
        elif name.endswith(".tlog"):
            kind = "tlog"
        elif name.endswith("-truth.csv"):
            kind = "truth"
        elif name == "trace.csv":
            kind = "trace"
        else:
            kind = "other"
        out[kind].append((url, name))
    for kind in ("tlog", "truth"):  # a reused report folder keeps earlier runs' logs: the newest is this run's
        if len(out[kind]) > 1:  # (their names start with the UTC time stamp: sorted by name is by time)
            *older, newest = sorted(out[kind], key=lambda item: item[1])
            out[kind] = [newest]
            out["earlier"] += older
    rank = {p: i for i, p in enumerate(PLOT_ORDER)}
    out["plot"].sort(key=lambda item: (rank.get(Path(item[1]).stem, len(rank)), item[1]))
    return out


def _summary_rows(
    results: Sequence[ScenarioResult],
    airframes: Sequence[str],
    determinism: dict[str, tuple[bool, str]],
    checked: bool,
) -> list[str]:
    rows = []
    for r, af in zip(results, airframes):
        det = determinism.get(r.name)
        word = _word(r, det)
        seed = "" if r.seed is None else str(r.seed)
        name = f'<a href="#{anchor(r.name)}">{esc(r.name)}</a>'
        if r.skipped:
            cells = [name, esc(af), verdict(word), "-", "-", "-", esc(seed)]
            cells += ["-"] if checked else []
            cells.append(esc(f"skipped: {r.skipped}"))
        else:
            passed = sum(c.passed for c in r.checks)
            cells = [
                name,
                esc(af),
                verdict(word),
                f"{passed}/{len(r.checks)}",
                f"{r.sim_time_s:.1f}",
                f"{r.wall_time_s:.1f}",
                esc(seed),
            ]
            if checked:
                cells.append(esc("-" if det is None else ("identical" if det[0] else "DIFFERENT")))
            fails = r.failures + ([f"determinism: {det[1]}"] if det is not None and not det[0] else [])
            cells.append(esc(fails[0]) if fails else "")
        classes = ["", "", "", "num", "num", "num", "num"] + (["mono"] if checked else []) + ["detail"]
        tds = "".join(f'<td class="{c}">{v}</td>' if c else f"<td>{v}</td>" for c, v in zip(classes, cells))
        rows.append(f'<tr class="{word}">{tds}</tr>')
    return rows


def _section(
    r: ScenarioResult, airframe: str, det: tuple[bool, str] | None, notes: Sequence[str], report_dir: Path
) -> str:
    word = _word(r, det)
    seed = "-" if r.seed is None else str(r.seed)
    parts = [
        f'<section class="card {word}" id="{anchor(r.name)}">',
        f"<h2>{verdict(word)} {esc(r.name)}</h2>",
        f'<p class="meta">source <code>{esc(r.source)}</code> · airframe <code>{esc(airframe or "-")}</code>'
        f" · seed <code>{esc(seed)}</code>"
        + ("" if r.skipped else f" · {r.sim_time_s:.1f} s simulated in {r.wall_time_s:.1f} s")
        + "</p>",
    ]
    if r.skipped:
        parts.append(f"<p>Not flown: <code>{esc(r.skipped)}</code></p></section>")
        return "\n".join(parts)
    if r.reason:
        parts.append(f"<h3>Failure</h3><pre>{esc(r.reason)}</pre>")
    if r.crashed and r.crash_detail:
        at = "" if r.crash_t_s is None else f" at t={r.crash_t_s:.2f} s"
        parts.append(f"<p>Crash{esc(at)}: <code>{esc(r.crash_detail)}</code></p>")
    failed = [c for c in r.checks if not c.passed]
    passed = [c for c in r.checks if c.passed]
    if failed:
        rows = [
            f'<tr class="FAIL"><td>{verdict("FAIL")}</td><td class="detail">{esc(c.expectation)}</td>'
            f'<td class="detail">{esc(c.detail)}</td><td class="num">{_at(c.at_s)}</td></tr>'
            for c in failed
        ]
        parts.append("<h3>Failed expectations</h3>" + table(["", "expectation", "value / detail", "t s"], rows))
    if det is not None:
        parts.append(
            f"<p>Determinism (flown twice): {verdict('PASS' if det[0] else 'FAIL')} <code>{esc(det[1])}</code></p>"
        )
    if passed:
        rows = [
            f'<tr class="PASS"><td class="detail">{esc(c.expectation)}</td><td class="detail">{esc(c.detail)}</td></tr>'
            for c in passed
        ]
        parts.append(
            f"<details{' open' if not failed and not r.reason else ''}><summary>{len(passed)} of {len(r.checks)} "
            f"expectations passed</summary>{table(['expectation', 'value / detail'], rows)}</details>"
        )
    elif r.checks:
        parts.append(f"<p>0 of {len(r.checks)} expectations passed.</p>")
    if r.modes:
        parts.append(f'<p>modes: <span class="mono">{esc(" > ".join(r.modes))}</span></p>')
    for n in notes:
        parts.append(f"<p>note: <code>{esc(n)}</code></p>")
    files = _files(r, report_dir)
    links = [link(u, f"tlog ({n})") for u, n in files["tlog"]]
    links += [link(u, f"truth CSV ({n})") for u, n in files["truth"]]
    links += [link(u, "trace.csv (10 Hz)") for u, _ in files["trace"]]
    links += [link(u, n) for u, n in files["other"]]
    links += [link(u, f"earlier run: {n}") for u, n in files["earlier"]]
    if links:
        parts.append(f'<p class="links">{"".join(links)}</p>')
    if r.statustexts:
        shown = r.statustexts[:MAX_MESSAGES]
        more = len(r.statustexts) - len(shown)
        lines = "\n".join(f"{t:8.2f}  {text}" for t, text in shown) + (f"\n... {more} more in the tlog" if more else "")
        parts.append(
            f"<details><summary>{len(r.statustexts)} vehicle messages (STATUSTEXT)</summary>"
            f"<pre>{esc(lines)}</pre></details>"
        )
    parts.append(figures((u, Path(n).stem) for u, n in files["plot"]))
    parts.append("</section>")
    return "\n".join(p for p in parts if p)


def _at(at_s: float | None) -> str:
    return "" if at_s is None else f"{at_s:.1f}"


def run_page(
    results: Sequence[ScenarioResult],
    report_dir: str | Path,
    *,
    determinism: dict[str, tuple[bool, str]] | None = None,
    check_determinism: bool = False,
    airframes: Sequence[str] | None = None,
    notes: Mapping[str, Sequence[str]] | None = None,
    wall_s: float | None = None,
    junit: str | None = "junit.xml",
    title: str = "Scenario report",
) -> str:
    """index.html of a `sitl scenario run` report in report_dir: the summary table, then one
    section per scenario (failures with their values, passed checks, modes, files, plots).

    results: in file order; determinism: name -> (identical, detail); airframes: the airframe
    of each result (default: its own field); notes: name -> reporting notes (a plot that could
    not be drawn); junit: the JUnit file's name in report_dir, or None."""
    report_dir = Path(report_dir)
    determinism = determinism or {}
    notes = notes or {}
    afs = list(airframes) if airframes is not None else [r.airframe for r in results]
    checked = check_determinism or bool(determinism)
    words = [_word(r, determinism.get(r.name)) for r in results]
    n_pass, n_fail, n_skip = (words.count(w) for w in ("PASS", "FAIL", "SKIP"))
    totals = f"{n_pass} passed, {n_fail} failed" + (f", {n_skip} skipped" if n_skip else "")
    totals += f" in {wall_s:.1f} s" if wall_s is not None else ""
    head = ["scenario", "airframe", "verdict", "checks", "sim s", "wall s", "seed"]
    head += ["determinism"] if checked else []
    head.append("failure / skip reason")
    body = [
        f"<h1>{esc(title)} {verdict('FAIL' if n_fail else 'PASS')}</h1>",
        f'<p class="sub">{len(results)} scenario{"" if len(results) == 1 else "s"}'
        + (f" · {link(junit, junit)}" if junit else "")
        + "</p>",
        f'<p class="totals">{esc(totals)}</p>',
        table(head, _summary_rows(results, afs, determinism, checked), "summary"),
    ]
    for r, af in zip(results, afs):
        body.append(_section(r, af, determinism.get(r.name), notes.get(r.name, ()), report_dir))
    return page(title, "\n".join(body))


def write_page(path: str | Path, content: str) -> Path:
    """Write the page (UTF-8); returns its path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(content, encoding="utf-8")
    return path
