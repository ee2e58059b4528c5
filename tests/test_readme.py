"""The README runs: every ```python and ```bash block, as printed, from the repository's root
(the bash blocks activate .venv themselves). ```text blocks are synopses, not commands; a
block may be skipped only with a stated reason (`<!-- readme-test: skip (why) -->`)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
FENCE = re.compile(r"(?P<skip><!-- readme-test: skip \((?P<why>[^)]+)\) -->\n)?^```(?P<lang>[^\n]*)\n"
                   r"(?P<body>.*?)^```$", re.S | re.M)
RUNNABLE = ("python", "bash")
DOCUMENTATION = ("text", "json", "yaml")


def _blocks():
    out = []
    for m in FENCE.finditer(README):
        line = README.count("\n", 0, m.start("lang")) + 1
        out.append((line, m.group("lang").strip(), m.group("body"), m.group("why")))
    return out


BLOCKS = _blocks()


def test_every_block_is_labelled_and_skips_say_why():
    assert len(BLOCKS) >= 10
    for line, lang, _, why in BLOCKS:
        assert lang in RUNNABLE + DOCUMENTATION, f"README line {line}: a ``` block without a language"
        assert why is None or (lang in RUNNABLE and len(why) > 10), f"README line {line}"
    assert sum(1 for *_, why in BLOCKS if why) <= 3


@pytest.mark.parametrize("line, lang, body", [(line, lang, body) for line, lang, body, why in BLOCKS
                                              if lang in RUNNABLE and why is None],
                         ids=lambda v: str(v) if isinstance(v, int) else None)
def test_readme_block_runs(line, lang, body):
    command = [sys.executable, "-c", body] if lang == "python" else ["bash", "-euo", "pipefail", "-c", body]
    proc = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"README line {line} ({lang}):\n{proc.stdout[-1500:]}\n{proc.stderr[-3000:]}"
