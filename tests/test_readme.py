"""The README and the docs pages run: every ```python and ```bash block of README.md and
docs/*.md, as printed, from the repository's root (the bash blocks activate .venv
themselves). ```text blocks are synopses, not commands; a block may be skipped only with a
stated reason (`<!-- readme-test: skip (why) -->`)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"(?P<skip><!-- readme-test: skip \((?P<why>[^)]+)\) -->\n)?^```(?P<lang>[^\n]*)\n"
                   r"(?P<body>.*?)^```$", re.S | re.M)
RUNNABLE = ("python", "bash")
DOCUMENTATION = ("text", "json", "yaml")
README_LINES = 300  # #26: the README is a newcomer's path; the rest is in docs/


def _blocks():
    out = []
    for page in PAGES:
        text = page.read_text()
        for m in FENCE.finditer(text):
            line = text.count("\n", 0, m.start("lang")) + 1
            out.append((f"{page.relative_to(ROOT)}:{line}", m.group("lang").strip(), m.group("body"),
                        m.group("why")))
    return out


BLOCKS = _blocks()


def test_every_block_is_labelled_and_skips_say_why():
    assert len(BLOCKS) >= 10
    for where, lang, _, why in BLOCKS:
        assert lang in RUNNABLE + DOCUMENTATION, f"{where}: a ``` block without a language"
        assert why is None or (lang in RUNNABLE and len(why) > 10), where
    assert sum(1 for *_, why in BLOCKS if why) <= 3


def test_the_readme_is_short_and_its_links_resolve():
    """At most README_LINES lines, and every relative link of the README and the docs pages
    names a file or folder that exists."""
    assert len((ROOT / "README.md").read_text().splitlines()) <= README_LINES
    for page in PAGES:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if not target.startswith(("http://", "https://")):
                assert (page.parent / target).exists(), f"{page.relative_to(ROOT)}: link {target}"


RUNS = [(where, lang, body) for where, lang, body, why in BLOCKS if lang in RUNNABLE and why is None]


@pytest.mark.parametrize("where, lang, body", RUNS, ids=[where for where, *_ in RUNS])
def test_readme_block_runs(where, lang, body):
    command = [sys.executable, "-c", body] if lang == "python" else ["bash", "-euo", "pipefail", "-c", body]
    proc = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"{where} ({lang}):\n{proc.stdout[-1500:]}\n{proc.stderr[-3000:]}"
