"""The pointers to documentation hold: every repository path named in the code, the
scripts, the scenarios, the tests and the docs exists, and every figure a page shows is
committed."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: a repository path as the comments and pages write it, e.g. docs/improved.md
PATH = re.compile(
    r"(?<![\w/.])((?:docs|scripts|scenarios|tests|fjr_drake|diagrams)/[\w./-]+"
    r"\.(?:py|md|yaml|json|png|npz))"
)
#: a Markdown image: ![alt](path)
IMAGE = re.compile(r"!\[[^\]]*\]\(([^)\s]+)\)")


def _tracked(*suffixes: str) -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("needs a git checkout")
    return [ROOT / f for f in out.split() if f.endswith(suffixes)]


def test_every_named_repository_path_exists():
    missing = []
    for path in _tracked(".py", ".md", ".yaml", ".toml"):
        for match in PATH.finditer(path.read_text(encoding="utf-8")):
            name = match.group(1).rstrip(".")
            if not (ROOT / name).exists():
                missing.append(f"{path.relative_to(ROOT)} -> {name}")
    assert not missing, missing


def test_every_figure_of_the_docs_is_committed_and_no_page_points_outside():
    tracked = {p.resolve() for p in _tracked(".png", ".svg", ".gif")}
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = page.read_text(encoding="utf-8")
        for target in IMAGE.findall(text):
            assert (page.parent / target).resolve() in tracked, f"{page.name}: {target}"
        assert "../" not in re.sub(r"https?://\S+", "", text), page.name


def test_the_improved_law_page_is_there():
    """The code points to docs/improved.md for its derivation, ablation and figures."""
    text = (ROOT / "docs" / "improved.md").read_text(encoding="utf-8")
    for heading in ("period rule", "Motor-side", "Measured", "ablation", "costs"):
        assert heading.lower() in text.lower(), heading
