"""The repository is self-contained: no tracked file refers to notes outside it.

Design notes live in ``docs/``; a clone must be able to follow every reference, so code, tests,
configs and the README cite ``docs/<file>.md`` and every such file exists.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# This file is the only one allowed to spell them (it is left out of the scan).
FORBIDDEN = [
    re.compile(r"\.\./" + "shared"),
    re.compile(r"\b" + "shared/"),
    re.compile(r"\b" + "DESIGN" + r"(\.md|\s*§)"),
    re.compile(r"\b" + "STYLE" + r"\.md"),
    re.compile(r"(?<![\w/])" + "arcos" + r"\.md"),  # bare name: only docs/ may say it
]
DOC_REF = re.compile(r"\bdocs/([\w-]+\.md)")
MD_LINK = re.compile(r"\]\(([^)#\s]+\.md)(#[^)]*)?\)")


def tracked_files() -> list[Path]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(
        ["git", "-C", str(ROOT), "ls-files"], capture_output=True, text=True, check=True
    ).stdout
    return [ROOT / line for line in out.splitlines() if (ROOT / line).is_file()]


def text_of(path: Path) -> str | None:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        return None


def test_no_file_refers_outside_the_repository() -> None:
    hits = []
    for path in tracked_files():
        text = text_of(path)
        if text is None or path == Path(__file__).resolve():
            continue
        in_docs = path.parent == ROOT / "docs"
        for pattern in FORBIDDEN[:-1] if in_docs else FORBIDDEN:
            for match in pattern.finditer(text):
                line = text.count("\n", 0, match.start()) + 1
                hits.append(f"{path.relative_to(ROOT)}:{line}: {match.group(0)}")
    assert hits == []


def test_every_cited_doc_exists() -> None:
    missing = []
    for path in tracked_files():
        text = text_of(path) or ""
        for name in DOC_REF.findall(text):
            if not (ROOT / "docs" / name).is_file():
                missing.append(f"{path.relative_to(ROOT)}: docs/{name}")
    assert missing == []


def test_markdown_links_resolve() -> None:
    broken = []
    for path in tracked_files():
        if path.suffix != ".md":
            continue
        for target, _ in MD_LINK.findall(path.read_text(encoding="utf-8")):
            if "://" not in target and not (path.parent / target).is_file():
                broken.append(f"{path.relative_to(ROOT)}: {target}")
    assert broken == []


def test_the_patterns_catch_what_they_must() -> None:
    # the oracle: lines the issue quotes as offenders must match, the fixed forms must not
    bad = ["see ../" + "shared/DESIGN.md", "DESIGN" + " §2 step 3", "(" + "arcos.md §4.1)"]
    good = ["see docs/algorithm.md", "(docs/arcos.md §4.1)"]
    assert all(any(p.search(s) for p in FORBIDDEN) for s in bad)
    assert not any(p.search(s) for p in FORBIDDEN for s in good)
