"""The repository explains itself: every reference to a `*.md` file in a docstring or comment
of the code names a file in the repository, and every section it gives is a heading there.

A reference is a path ending in `.md` (relative to the repository root: `docs/mavsdk.md`,
`scenarios/README.md`), optionally followed by sections: `§10`, `§4.4.1`, `§4-§6, §8`,
`§2 and §9` (the form docs/ uses), or the older `section 6` / bare `A.3`, so that a reference
in either style is checked. A section is found when the file has a heading numbered so
(`## 10. ...`, `### 4.4.1 ...`). Ordinary string literals and URLs are not references.
"""

from __future__ import annotations

import ast
import io
import re
import tokenize
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CODE_DIRS = ("sitl", "firmware_bridge", "scenarios", "sitl_runtime", "sitl_pytest", "sitl_cli", "tests")

_ID = r"(?:\d+(?:\.\d+)*|[A-Z](?:\.\d+)*)(?!\w)"
_SEC = r"(?:§[ \t]*|sections?[ \t]+)?" + _ID
_SEP = r"[ \t]*(?:,|-|–|\band\b)[ \t]*"
REFERENCE = re.compile(
    r"(?<![\w/.:-])(?P<file>(?:[\w.-]+/)*[\w-]+\.md)(?![\w/])"
    r"(?:[ \t]*(?:\n[ \t]*(?:#[ \t]*)?)?(?P<sections>" + _SEC + r"(?:" + _SEP + _SEC + r")*))?"
)
HEADING = re.compile(r"^#{1,6}[ \t]+(?:§[ \t]*)?(?P<id>(?:\d+|[A-Z])(?:\.\d+)*)\.?(?=[ \t]|$)", re.MULTILINE)
# the team's notes outside the repository, as the code cited them before docs/: by letter and
# number after the word spec, or by an absolute path under the work directory
OUTSIDE = re.compile(r"/work/[\w/.-]+|\bspecs?[ \t]+[A-D](?:\.\d+)?(?:-[A-D]\.\d+)?(?![\w.])")
MD_LINK = re.compile(r"\[[^\]]*\]\((?P<target>[^)#\s]+)(?:#[^)]*)?\)")


@dataclass(frozen=True)
class Reference:
    where: str  # "path:line" of the docstring or comment
    file: str  # as written, relative to the repository root
    sections: tuple[str, ...]  # every section it names, ranges expanded ("4-6" -> 4, 5, 6)


def _sections(text: str | None) -> tuple[str, ...]:
    """The section ids of a reference's tail, a range ("4-6", "A.4-A.6") expanded."""
    out: list[str] = []
    dash = False
    for tok in re.findall(_ID + r"|[-–]", re.sub(r"\bsections?\b|§", " ", text or "")):
        if tok in ("-", "–"):
            dash = True
            continue
        if dash and out:
            a, b = out[-1].split("."), tok.split(".")
            if len(a) == len(b) and a[:-1] == b[:-1] and a[-1].isdigit() and b[-1].isdigit():
                out.extend(".".join(a[:-1] + [str(k)]) for k in range(int(a[-1]) + 1, int(b[-1])))
        out.append(tok)
        dash = False
    return tuple(dict.fromkeys(out))


def references(text: str, path: str = "", line: int = 1) -> list[Reference]:
    """The references in text, which starts at `line` of `path`."""
    return [
        Reference(f"{path}:{line + text.count(chr(10), 0, m.start())}", m.group("file"), _sections(m.group("sections")))
        for m in REFERENCE.finditer(text)
    ]


def prose(path: Path) -> Iterator[tuple[int, str]]:
    """(first line, text) of every docstring and of every run of comments on consecutive lines."""
    src = path.read_text(encoding="utf-8")
    run: list[str] = []
    start = last = 0
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type != tokenize.COMMENT:
            continue
        line = tok.start[0]
        if run and line != last + 1:
            yield start, "\n".join(run)
            run = []
        if not run:
            start = line
        run.append(tok.string)
        last = line
    if run:
        yield start, "\n".join(run)
    for node in ast.walk(ast.parse(src, str(path))):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if (
                isinstance(first, ast.Expr)
                and isinstance(first.value, ast.Constant)
                and isinstance(first.value.value, str)
            ):
                yield first.lineno, first.value.value


def headings(md: Path) -> set[str]:
    return {m.group("id") for m in HEADING.finditer(md.read_text(encoding="utf-8"))}


def problems(root: Path, dirs: tuple[str, ...] = CODE_DIRS) -> list[str]:
    """Every reference under root/dirs that names a missing file or a missing section."""
    out: list[str] = []
    cache: dict[Path, set[str]] = {}
    for d in dirs:
        for path in sorted((root / d).rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            for line, text in prose(path):
                out.extend(
                    f"{rel}:{line + text.count(chr(10), 0, m.start())}: {m.group(0)!r}: not in the repository"
                    for m in OUTSIDE.finditer(text)
                )
                for ref in references(text, rel, line):
                    target = (root / ref.file).resolve()
                    if root.resolve() not in target.parents or not target.is_file():
                        out.append(f"{ref.where}: {ref.file}: no such file in the repository")
                        continue
                    known = cache.setdefault(target, headings(target)) if ref.sections else set()
                    out.extend(
                        f"{ref.where}: {ref.file} §{s}: no such section heading" for s in ref.sections if s not in known
                    )
    return out


def test_every_docstring_reference_points_into_the_repository():
    assert (ROOT / "docs").is_dir()
    bad = problems(ROOT)
    assert not bad, "references that a clone cannot follow:\n" + "\n".join(bad)


def test_a_made_up_reference_fails(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "wire.md").write_text("# Wire\n\n## 1. One\n\n### 1.2 Sub\n\n## 2. Two\n\n## 4. Four\n")
    (tmp_path / "README.md").write_text("# Top\n")
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "mod.py").write_text(
        '"""Module: docs/wire.md §1.2 and README.md are fine; docs/wire.md §3 is not."""\n'
        "\n"
        "X = 1  # see docs/nosuch.md (spec B.3)\n"
        "NOT_A_REFERENCE = 'docs/alsonot.md §9'  # a string literal, not prose\n"
        "URL = 'https://example.org/x.md'  # https://example.org/docs/y.md is a URL\n"
        "\n"
        "\n"
        "def f():\n"
        '    """As docs/wire.md §1-§4, §2 and section 9."""\n'
        "\n"
        "\n"
        "# an old note split over two lines: mavsdk.md\n"
        "# section 10\n"
        "class C:\n"
        '    """docs/wire.md\n    §1.3 after a line break."""\n'
    )
    got = problems(tmp_path, ("pkg",))
    assert got == [
        "pkg/mod.py:3: 'spec B.3': not in the repository",
        "pkg/mod.py:3: docs/nosuch.md: no such file in the repository",
        "pkg/mod.py:12: mavsdk.md: no such file in the repository",
        "pkg/mod.py:1: docs/wire.md §3: no such section heading",
        "pkg/mod.py:9: docs/wire.md §3: no such section heading",
        "pkg/mod.py:9: docs/wire.md §9: no such section heading",
        "pkg/mod.py:15: docs/wire.md §1.3: no such section heading",
    ], got
    # the same file with only good references passes
    (pkg / "mod.py").write_text('"""docs/wire.md §1, §1.2, §4 and README.md."""\n')
    assert problems(tmp_path, ("pkg",)) == []


def test_reference_syntax():
    refs = references("(docs/mavsdk.md §4-§6, §8, §10; docs/qgc.md §2 and §9) scenarios/README.md.")
    assert [(r.file, r.sections) for r in refs] == [
        ("docs/mavsdk.md", ("4", "5", "6", "8", "10")),
        ("docs/qgc.md", ("2", "9")),
        ("scenarios/README.md", ()),
    ]
    old = references("(firmware_bridge.md A.4-A.6, qgc.md section 7.1, specs/qgc.md 2, 5)")
    assert [(r.file, r.sections) for r in old] == [
        ("firmware_bridge.md", ("A.4", "A.5", "A.6")),
        ("qgc.md", ("7.1",)),
        ("specs/qgc.md", ("2", "5")),
    ]


def test_docs_sections_are_numbered_once_and_their_links_resolve():
    docs = sorted((ROOT / "docs").glob("*.md"))
    assert {
        "architecture.md",
        "mavsdk.md",
        "qgc.md",
        "px4_bridge.md",
        "ardupilot_bridge.md",
        "firmware_builds.md",
        "airframes.md",
    } <= {p.name for p in docs}
    bad = []
    for md in docs:
        text = md.read_text(encoding="utf-8")
        ids = [m.group("id") for m in HEADING.finditer(text)]
        bad += [f"{md.name}: section {i} twice" for i in sorted({i for i in ids if ids.count(i) > 1})]
        for m in MD_LINK.finditer(text):
            target = m.group("target")
            if "://" not in target and not (md.parent / target).exists():
                bad.append(f"{md.name}: link to {target}: no such file")
    assert not bad, "\n".join(bad)
