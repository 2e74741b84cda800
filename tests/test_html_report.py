"""The report's index.html (docs/reports.md): for `sitl scenario run --report` (a pass, a failed
expectation, a skip, determinism checked) and `sitl scenario sweep --report --keep-logs` (two
flights, one failing): every link and image is relative and resolves inside the report, the
tables say what the CLI and the JUnit say; and a real headless Chromium loads both pages with
no error, no request off the report, every image decoded, and a screenshot that shows them."""

from __future__ import annotations

import csv
import io
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import matplotlib.image as mpimg
import numpy as np
import pytest

from short_flights import takeoff_then
from sitl_cli.scenario_cli import run_cli
from test_campaign import SHORT_HOVER
from test_scenario_report import SHORT, TOO_HIGH

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
PLOTS = ("track", "altitude", "attitude", "speed", "setpoints")
SKIP_REASON = 'a <b>"test"</b> & not for x500'  # markup in a reason: must come out as text
NOT_HERE = takeoff_then("not_here", seed=3, tables=f"[metadata.not_for]\nx500 = '{SKIP_REASON}'")
SWEEP_VARY = ["--vary", "expect[1].value=10,0.1"]  # max_tilt_deg: 10 passes, 0.1 fails


# ---------------------------------------------------------------------------- reading the page
class Page(HTMLParser):
    """What the tests look at: links, images, ids, the text, and the rows of table.summary."""

    def __init__(self, text: str):
        super().__init__(convert_charrefs=True)
        self.hrefs: list[str] = []
        self.srcs: list[str] = []
        self.ids: set[str] = set()
        self.tags: set[str] = set()
        self.text: list[str] = []
        self.summary: list[list[str]] = []
        self._in_summary = False
        self._cell: list[str] | None = None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.add(tag)
        if "id" in a:
            self.ids.add(a["id"])
        if tag == "a" and "href" in a:
            self.hrefs.append(a["href"])
        if tag in ("img", "script", "link", "iframe", "source") and "src" in a:
            self.srcs.append(a["src"])
        if tag == "table" and "summary" in (a.get("class") or "").split():
            self._in_summary = True
        if self._in_summary and tag == "tr":
            self.summary.append([])
        if self._in_summary and tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag):
        if tag == "table":
            self._in_summary = False
        if self._cell is not None and tag in ("td", "th"):
            self.summary[-1].append(" ".join("".join(self._cell).split()))
            self._cell = None

    def handle_data(self, data):
        self.text.append(data)
        if self._cell is not None:
            self._cell.append(data)

    def table(self) -> dict[str, dict[str, str]]:
        """table.summary as {first cell: {column title: cell}}."""
        head, *rows = self.summary
        return {r[0]: dict(zip(head, r)) for r in rows}


def check_links(report: Path) -> Page:
    """Parse DIR/index.html; every href/src is relative and names a file in DIR (or an id)."""
    text = (report / "index.html").read_text(encoding="utf-8")
    page = Page(text)
    assert {"script", "link", "iframe"}.isdisjoint(page.tags), "one file: no script, stylesheet or frame"
    assert "http://" not in text and "https://" not in text and "@import" not in text, "no network resource"
    for url in page.hrefs + page.srcs:
        parts = urlsplit(url)
        assert not parts.scheme and not parts.netloc and not url.startswith("/"), url
        if not parts.path:
            assert parts.fragment in page.ids, url
            continue
        target = (report / unquote(parts.path)).resolve()
        assert target.is_relative_to(report.resolve()) and target.is_file(), url
    return page


def files_linked(page: Page, report: Path) -> set[Path]:
    return {(report / unquote(u)).resolve() for u in page.hrefs + page.srcs if not u.startswith("#")}


# ---------------------------------------------------------------------------- the two reports
@pytest.fixture(scope="module")
def run_report(tmp_path_factory) -> tuple[int, str, Path]:
    """short_hover passes, too_high fails an expectation, not_here is skipped; determinism checked."""
    d = tmp_path_factory.mktemp("html_run")
    files = []
    for name, text in (
        ("short_hover", SHORT.format(name="short_hover", seed=1, extra="")),
        ("too_high", SHORT.format(name="too_high", seed=2, extra=TOO_HIGH)),
        ("not_here", NOT_HERE),
    ):
        (d / f"{name}.toml").write_text(text)
        files.append(str(d / f"{name}.toml"))
    out = io.StringIO()
    code = run_cli(files, report=d / "report", out=out, jobs=2, check_determinism=True)
    return code, out.getvalue(), d / "report"


@pytest.fixture(scope="module")
def sweep_report(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    d = tmp_path_factory.mktemp("html_sweep")
    (d / "short_hover.toml").write_text(SHORT_HOVER)
    report = d / "report"
    p = subprocess.run(
        [sys.executable, "-m", "sitl_cli.main", "scenario", "sweep", str(d / "short_hover.toml"), *SWEEP_VARY]
        + ["--workers", "1", "--report", str(report), "--keep-logs"],
        capture_output=True,
        text=True,
        timeout=150,
    )
    return p, report


@pytest.mark.timeout(120)
def test_run_report_page_links_resolve_and_its_table_says_what_the_run_said(run_report):
    code, out, report = run_report
    assert code == 1
    assert f"report: {report} (open {report / 'index.html'})" in out
    page = check_links(report)
    linked = files_linked(page, report)
    for name in ("short_hover", "too_high"):
        folder = report / name
        assert {(folder / f"{p}.png").resolve() for p in PLOTS} <= {(report / unquote(s)).resolve() for s in page.srcs}
        logs = [f for f in folder.iterdir() if f.name.endswith((".tlog", "-truth.csv")) or f.name == "trace.csv"]
        assert len(logs) == 3 and {f.resolve() for f in logs} <= linked, name
    assert (report / "junit.xml").resolve() in linked

    table = page.table()
    assert list(table) == ["short_hover", "too_high", "not_here"], "file order"
    cli = {
        line.split()[0]: line.split()
        for line in out.splitlines()
        if line.split()[:1] in (["short_hover"], ["too_high"])
    }
    junit = {c.get("name"): c for c in ET.parse(report / "junit.xml").getroot().iter("testcase")}
    for name, verdict, checks, seed in (("short_hover", "PASS", "2/2", "1"), ("too_high", "FAIL", "2/3", "2")):
        row = table[name]
        assert (row["verdict"], row["checks"], row["seed"], row["determinism"]) == (verdict, checks, seed, "identical")
        assert row["sim s"] == cli[name][4], "simulated time as the CLI's table"
        assert row["wall s"] == f"{float(junit[name].get('time')):.1f}", "wall time as the JUnit's"
    assert table["too_high"]["failure / skip reason"].startswith("reach (north_m=0.0, east_m=0.0, alt_m=50.0")
    skipped = table["not_here"]
    assert (skipped["verdict"], skipped["seed"]) == ("SKIP", "3")
    assert skipped["failure / skip reason"] == f"skipped: not for x500: {SKIP_REASON}"

    text = " ".join("".join(page.text).split())
    failed = [line for line in junit["too_high"].find("system-out").text.splitlines() if line.startswith("FAIL ")]
    assert len(failed) == 1
    detail = failed[0].split(": ", 1)[1]  # 'closest 46.95 m at t=5.1 s, radius 1 m'
    assert detail.startswith("closest") and text.count(detail) >= 2, "in the table and the failed expectations"
    assert "Failed expectations" in text and "modes: HOLD > TAKEOFF > HOLD" in text
    raw = (report / "index.html").read_text(encoding="utf-8")
    assert "<b>" not in raw and "&lt;b&gt;&quot;test&quot;&lt;/b&gt; &amp;" in raw, "a reason is escaped"


@pytest.mark.timeout(180)
def test_sweep_report_page_links_resolve_and_lists_the_failed_flight(sweep_report):
    p, report = sweep_report
    assert p.returncode == 0, p.stderr
    assert f"open {report / 'index.html'})" in p.stdout
    page = check_links(report)
    linked = files_linked(page, report)
    assert {(report / "rows.csv").resolve(), (report / "campaign.json").resolve()} <= linked
    plots = sorted(report.glob("*.png"))
    assert len(plots) == 2 and {f.resolve() for f in plots} == {(report / unquote(s)).resolve() for s in page.srcs}
    kept = [f for f in (report / "logs").rglob("*") if f.is_file()]
    assert len(kept) == 6 and {f.resolve() for f in kept} <= linked, "each flight's tlog, truth CSV and trace"
    table = page.table()
    assert [(v["flights"], v["passed"], v["rate"]) for v in table.values()] == [("1", "1", "100%"), ("1", "0", "0%")]
    with open(report / "rows.csv", newline="") as f:
        failed = [r for r in csv.DictReader(f) if r["passed"] == "0"]
    assert len(failed) == 1
    text = " ".join("".join(page.text).split())
    detail = failed[0]["expect[1].max_tilt_deg.detail"]
    assert "Failed flights (1)" in text and f"expect[1].max_tilt_deg: {detail}" in text


# ---------------------------------------------------------------------------- a real browser
@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """A headless Debian Chromium under Playwright, with a fresh profile and nothing to fetch."""
    why = None
    if not os.path.exists(CHROMIUM):
        why = f"{CHROMIUM} missing (apt-get install chromium)"
    else:
        try:
            from playwright.sync_api import sync_playwright
        except ImportError:
            why = "playwright is not installed (pip install -e '.[test]')"
    if why is not None:
        if os.environ.get("SITL_REQUIRE_BROWSER") == "1":
            pytest.fail(f"SITL_REQUIRE_BROWSER=1: {why}")
        pytest.skip(why)
    with sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")),
            executable_path=CHROMIUM,
            headless=True,
            args=CHROMIUM_ARGS,
            viewport={"width": 1280, "height": 900},
            device_scale_factor=1,
        )
        try:
            yield context
        finally:
            context.close()


def load(context, report: Path) -> dict:
    """Open DIR/index.html, take DIR/screenshot.png, and return what was seen."""
    page = context.new_page()
    seen: dict = {"errors": [], "requests": [], "failed": []}
    page.on("console", lambda m: m.type == "error" and seen["errors"].append(m.text))
    page.on("pageerror", lambda e: seen["errors"].append(str(e)))
    page.on("request", lambda r: seen["requests"].append(r.url))
    page.on("requestfailed", lambda r: seen["failed"].append(f"{r.url}: {r.failure}"))
    try:
        page.goto((report / "index.html").resolve().as_uri(), wait_until="load", timeout=30_000)
        seen["images"] = page.evaluate(
            "Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth])"
        )
        seen["table_visible"] = page.locator("table.summary").is_visible()
        seen["size"] = page.evaluate("[document.documentElement.scrollWidth, document.documentElement.scrollHeight]")
        # boxes relative to the document (the page is scrolled to the top, as the screenshot starts)
        seen["table_box"] = page.locator("table.summary").bounding_box()
        seen["img_boxes"] = [page.locator("img").nth(i).bounding_box() for i in range(len(seen["images"]))]
        page.screenshot(path=str(report / "screenshot.png"), full_page=True)
    finally:
        page.close()
    return seen


def inside(box: dict, width: int, height: int) -> bool:
    return (
        box["width"] > 50
        and box["height"] > 20
        and box["x"] >= 0
        and box["y"] >= 0
        and (box["x"] + box["width"] <= width and box["y"] + box["height"] <= height)
    )


def near(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 6) -> int:
    """How many pixels are within tol of the colour (0..255 per channel)."""
    return int((np.abs(img[..., :3] * 255 - np.array(rgb)) <= tol).all(axis=-1).sum())


def check_in_browser(context, report: Path, images: int) -> np.ndarray:
    seen = load(context, report)
    assert seen["errors"] == [] and seen["failed"] == [], seen
    assert seen["requests"] and all(u.startswith("file://") for u in seen["requests"]), seen["requests"]
    assert len(seen["images"]) == images
    assert all(complete and width > 0 for _, complete, width in seen["images"]), seen["images"]
    assert seen["table_visible"]
    shot = mpimg.imread(report / "screenshot.png")
    height, width = shot.shape[:2]
    assert [width, height] == seen["size"] and width >= 1280, "the whole page, at 1 px per CSS px"
    assert inside(seen["table_box"], width, height)
    assert all(inside(b, width, height) for b in seen["img_boxes"])
    for box in seen["img_boxes"]:  # a plot is drawn there (axes, text, lines), not a blank or a broken image
        x, y, w, h = (round(box[k]) for k in ("x", "y", "width", "height"))
        inked = (shot[y : y + h, x : x + w, :3] < 0.8).any(axis=-1).mean()
        assert inked > 0.02, (box, inked)
    return shot


@pytest.mark.timeout(120)
def test_run_report_loads_cleanly_in_headless_chromium(browser, run_report):
    _, _, report = run_report
    shot = check_in_browser(browser, report, images=2 * len(PLOTS))
    assert shot.shape[0] > 2000, "two scenarios' sections with their plots below the table"
    seen_table = shot[:600]  # the summary table is at the top: its verdict badges are drawn
    for rgb in ((218, 251, 225), (255, 235, 233), (255, 248, 197)):  # PASS, FAIL, SKIP backgrounds
        assert near(seen_table, rgb) > 100, rgb


@pytest.mark.timeout(180)
def test_sweep_report_loads_cleanly_in_headless_chromium(browser, sweep_report):
    p, report = sweep_report
    assert p.returncode == 0, p.stderr
    check_in_browser(browser, report, images=2)
