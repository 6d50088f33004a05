"""The documentation is the repository's own, and its section links resolve.

* No file of the repository (tracked, or untracked and not ignored) names the notes
  or the folder that lived outside it during development; the strings searched for
  are built by concatenation so that this file does not contain them.
* Every ``docs/semantics.md`` section cited in ``src/``, ``tests/``, ``benchmarks/``
  or ``README.md`` (the file name, ``#`` and an anchor) is a heading of
  ``docs/semantics.md``, with GitHub's anchor rules; so are the page's own ``(#...)``
  links.
"""

from __future__ import annotations

import os
import re
import subprocess
import unicodedata
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SEMANTICS = ROOT / "docs" / "semantics.md"

OUTSIDE = (
    "DESIGN" + ".md",
    ".." + "/shared",
    "/work" + "/shared",
)
"""Names of things outside the repository that no file may mention."""

CITATION = re.compile(re.escape("docs/semantics" + ".md") + "#([\\w-]+)")
LOCAL_LINK = re.compile("\\]\\(" + "#([\\w-]+)\\)")
CITING = ("src", "tests", "benchmarks")
SKIP_DIRS = {".git", ".venv", "__pycache__", ".pytest_cache", ".mypy_cache", ".ruff_cache"}


def _git_files() -> list[Path] | None:
    """Tracked files plus untracked files that are not ignored (None without git)."""
    names: list[str] = []
    for extra in ([], ["--others", "--exclude-standard"]):
        try:
            res = subprocess.run(
                ["git", "ls-files", "-z", *extra],
                cwd=ROOT,
                capture_output=True,
                check=True,
            )
        except (OSError, subprocess.CalledProcessError):
            return None
        names += [n for n in res.stdout.decode("utf-8", "surrogateescape").split("\0") if n]
    return [ROOT / n for n in dict.fromkeys(names)]


def _walk(top: Path) -> Iterator[Path]:
    for dirpath, dirnames, filenames in os.walk(top):
        dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS and not d.endswith(".egg-info")]
        for f in filenames:
            yield Path(dirpath) / f


def repository_files() -> list[Path]:
    files = _git_files()
    if files is None:  # not a git checkout: every file but the usual generated folders
        files = list(_walk(ROOT))
    return [f for f in files if f.is_file()]


def test_no_file_names_anything_outside_the_repository() -> None:
    files = repository_files()
    assert any(f.name == "README.md" for f in files)
    needles = [n.lower().encode() for n in OUTSIDE]
    offenders = []
    for f in files:
        data = f.read_bytes().lower()
        for needle, shown in zip(needles, OUTSIDE, strict=True):
            if needle in data:
                line = data[: data.index(needle)].count(b"\n") + 1
                offenders.append(f"{f.relative_to(ROOT)}:{line}: {shown}")
    assert not offenders, "files point outside the repository:\n" + "\n".join(offenders)


def github_slug(heading: str) -> str:
    """The anchor GitHub gives a Markdown heading."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links: their text
    text = text.replace("`", "").strip().lower()
    kept = []
    for ch in text:
        if ch in " -_" or unicodedata.category(ch)[0] in "LNM":
            kept.append(ch)
    return "".join(kept).replace(" ", "-")


def anchors(markdown: str) -> set[str]:
    """Every heading anchor of a Markdown text (duplicates get -1, -2, ...)."""
    seen: dict[str, int] = {}
    out: set[str] = set()
    fence: str | None = None
    for line in markdown.splitlines():
        stripped = line.lstrip()
        if stripped.startswith(("```", "~~~")):
            mark = stripped[:3]
            fence = None if fence == mark else (fence or mark)
            continue
        if fence is not None:
            continue
        m = re.match(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        slug = github_slug(m.group(2))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def test_github_slug() -> None:
    assert github_slug("GraphQuery") == "graphquery"
    assert github_slug("Query-until-Confident-Workload-Aware") == (
        "query-until-confident-workload-aware"
    )
    assert github_slug("Reference timings and targets") == "reference-timings-and-targets"
    assert github_slug("What a person answers (M1-M4)") == "what-a-person-answers-m1-m4"
    assert anchors("# A\n## A\n```\n# not a heading\n```\n### `B` c\n") == {"a", "a-1", "b-c"}


def citing_files() -> Iterator[Path]:
    yield ROOT / "README.md"
    for d in CITING:
        yield from (f for f in _walk(ROOT / d) if f.is_file())


def test_every_cited_section_exists() -> None:
    assert SEMANTICS.is_file(), "docs/semantics.md is missing"
    known = anchors(SEMANTICS.read_text(encoding="utf-8"))
    cited: dict[str, list[str]] = {}
    for f in citing_files():
        try:
            text = f.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue  # binary data
        for k, line in enumerate(text.splitlines(), start=1):
            for m in CITATION.finditer(line):
                cited.setdefault(m.group(1), []).append(f"{f.relative_to(ROOT)}:{k}")
    assert len(cited) >= 10, f"expected the code to cite docs/semantics.md, found {cited}"
    missing = {a: where for a, where in cited.items() if a not in known}
    assert not missing, "cited sections missing from docs/semantics.md: " + "; ".join(
        f"#{a} ({', '.join(w)})" for a, w in sorted(missing.items())
    )


def test_semantics_page_links_resolve() -> None:
    text = SEMANTICS.read_text(encoding="utf-8")
    known = anchors(text)
    broken = sorted({m.group(1) for m in LOCAL_LINK.finditer(text)} - known)
    assert not broken, f"docs/semantics.md links to missing sections: {broken}"


def test_readme_points_to_the_semantics() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "## Documentation" in readme
    assert "(docs/semantics.md" in readme
