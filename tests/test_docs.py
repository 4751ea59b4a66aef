"""The documentation: the README stays short and points into docs/, which builds as a site
with every link resolved (mkdocs --strict)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_readme_is_short_and_every_link_of_it_resolves():
    text = (ROOT / "README.md").read_text()
    assert len(text.encode()) <= 15_000
    assert text.count("```bash") >= 2  # the two commands of the quick start
    for target in re.findall(r"\]\(((?:docs|examples)/[^)#]+)\)", text):
        assert (ROOT / target).exists(), target


def test_the_docs_build_strictly(tmp_path):
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site"),
                           "--config-file", str(ROOT / "mkdocs.yml")], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tmp_path / "site" / "testing" / "index.html").exists()


def test_every_page_is_in_the_navigation():
    nav = (ROOT / "mkdocs.yml").read_text()
    pages = sorted(p.name for p in (ROOT / "docs").glob("*.md"))
    assert pages and all(page in nav for page in pages)
