"""The contract and the method are in the repository, and nothing points outside it (issue 12)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SOURCES = [p for folder in ("mmv", "calibration", "eval", "hardware")
           for p in sorted((ROOT / folder).rglob("*.py"))]
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_link_of_a_page_is_a_file_of_the_repository(page):
    for target in LINK.findall(page.read_text()):
        if re.match(r"[a-z]+://", target):
            continue
        path = (page.parent / target).resolve()
        assert path.is_relative_to(ROOT) and path.exists(), (page.name, target)


def test_the_readme_and_the_conventions_link_the_contract_and_the_method():
    for page, prefix in ((ROOT / "README.md", "docs/"), (ROOT / "docs" / "conventions.md", "")):
        links = set(LINK.findall(page.read_text()))
        assert {f"{prefix}formats.md", f"{prefix}method.md"} <= links, page.name


@pytest.mark.parametrize("path", PAGES + SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_reference_leaves_the_repository(path):
    text = path.read_text()
    assert "../shared" not in text and "../paper" not in text
    # formats.md and method.md are docs/ pages: named so outside docs/.
    if path.parent.name != "docs":
        bare = re.findall(r"(?<![\w/.-])(?:formats|method)\.md", text)
        assert not bare, bare
