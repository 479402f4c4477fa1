"""The project's documents: every cited document exists, no private note is cited, CITATION.cff is valid.

A source file, config, test, benchmark, notebook or document that names a document (``docs/*.md``, a
root-level ``*.md``, ``LICENSE``, ``CITATION.cff``) or a section of one (``docs/data.md, "Labels"``) must
name something the repository has, so that no pointer in a docstring leads nowhere.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
SCANNED = ("src", "conf", "tests", "benchmarks", "notebooks", "docs", "README.md")
SUFFIXES = {".py", ".yaml", ".yml", ".md", ".ipynb", ".toml", ".txt", ".cfg", ".ini"}
SKIPPED_DIRS = {"__pycache__", ".ipynb_checkpoints"}

# Notes that are not part of the repository; built from pieces so that this file does not name them.
FORBIDDEN = tuple(name + ".md" for name in ("CONVENTIONS", "DATA-GENERATION", "DESIGN"))

_TOP = r"(?:docs|src|tests|benchmarks|notebooks|conf)"
# a repo-relative document path in any text: a Markdown file under a top folder, an upper-case root-level
# Markdown file, the licence or the citation file
_DOC_PATH = re.compile(
    rf"(?<![\w./{{}}-])((?:{_TOP}/[\w./-]*\.md)|(?:[A-Z][A-Z0-9_-]*\.md)|LICENSE|CITATION\.cff)(?![\w-])"
)
# a section cited after a document path: the path, a comma, the section title in double quotes
_SECTION = re.compile(r"(docs/[\w./-]+\.md),? \"([^\"]+)\"")
# in Markdown: link targets and back-ticked repo-relative paths of files
_LINK = re.compile(r"\]\(([^)\s]+)\)")
_TICKED = re.compile(rf"`({_TOP}/[\w./-]+\.\w+)`")
_HEADING = re.compile(r"^#{1,6}\s+(.+?)\s*$", re.MULTILINE)


def scanned_files() -> Iterator[Path]:
    """Text files of the scanned folders (each once, whatever symlinks lead to it)."""
    seen: set[Path] = set()
    for entry in SCANNED:
        path = REPO / entry
        candidates = [path] if path.is_file() else sorted(path.rglob("*")) if path.is_dir() else []
        for file in candidates:
            if not file.is_file() or file.suffix not in SUFFIXES or SKIPPED_DIRS & set(file.parts):
                continue
            if ".egg-info" in str(file) or file.resolve() in seen:
                continue
            seen.add(file.resolve())
            yield file


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def headings(doc: Path) -> set[str]:
    """Section titles of a Markdown file."""
    return {h.strip("`").strip() for h in _HEADING.findall(doc.read_text(encoding="utf-8"))}


def cited(file: Path) -> Iterator[tuple[Path, str | None]]:
    """(repo path, anchor or section) of every document ``file`` names."""
    text = file.read_text(encoding="utf-8", errors="replace")
    for match in _DOC_PATH.finditer(text):
        yield REPO / match.group(1), None
    for doc, section in _SECTION.findall(text):
        yield REPO / doc, section
    if file.suffix == ".md":
        for target in _LINK.findall(text):
            if re.match(r"^[a-z]+:", target) or target == "#":
                continue
            path, _, anchor = target.partition("#")
            yield (file.parent / path if path else file), anchor or None
        for path in _TICKED.findall(text):
            yield REPO / path, None


def test_cited_documents_exist() -> None:
    missing = []
    for file in scanned_files():
        for doc, section in cited(file):
            where = f"{file.relative_to(REPO)} -> {doc.resolve().relative_to(REPO.resolve())}"
            if not doc.exists():
                missing.append(where)
            elif section is not None and doc.suffix == ".md":
                titles = headings(doc)
                if section not in titles and section not in {slug(t) for t in titles}:
                    missing.append(f"{where}, section {section!r}")
    assert not missing, "cited documents or sections that do not exist:\n" + "\n".join(sorted(set(missing)))


def test_the_scan_finds_the_docs() -> None:
    """The scan sees the docs and the docstrings that cite them (so the test above is not vacuous)."""
    names = {f.relative_to(REPO).as_posix() for f in scanned_files()}
    assert {"docs/data.md", "docs/conventions.md", "src/t4m/layout/names.py"} <= names
    docs = {d.resolve() for d, _ in cited(REPO / "src" / "t4m" / "layout" / "names.py")}
    assert (REPO / "docs" / "data.md").resolve() in docs
    assert slug("Differences from Habitat and SMNet") == "differences-from-habitat-and-smnet"


def test_no_private_notes_are_cited() -> None:
    offenders = [
        f"{file.relative_to(REPO)}: {name}"
        for file in scanned_files()
        for name in FORBIDDEN
        if name in file.read_text(encoding="utf-8", errors="replace")
    ]
    assert not offenders, "files that name notes outside the repository:\n" + "\n".join(offenders)


@pytest.mark.parametrize("name", ["LICENSE", "THIRD_PARTY_NOTICES.md", "CITATION.cff"])
def test_root_documents_exist(name: str) -> None:
    assert (REPO / name).is_file()


def test_licence_is_the_declared_mit() -> None:
    text = (REPO / "LICENSE").read_text()
    assert text.startswith("MIT License")
    assert 'license = "MIT"' in (REPO / "pyproject.toml").read_text()


def test_citation_names_the_paper() -> None:
    cff = yaml.safe_load((REPO / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0"
    assert cff["type"] == "software" and cff["license"] == "MIT"
    papers = [cff["preferred-citation"], *cff["references"]]
    trans4map = [p for p in papers if p["title"].startswith("Trans4Map:")]
    assert len(trans4map) == 2  # the preferred citation, and the same paper among the references
    for paper in trans4map:
        assert paper["year"] == 2023
        assert "WACV" in paper["conference"]["name"]
        assert [a["family-names"] for a in paper["authors"]] == [
            "Chen",
            "Zhang",
            "Yang",
            "Peng",
            "Stiefelhagen",
        ]
