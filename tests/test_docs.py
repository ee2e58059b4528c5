"""The API reference builds (#26): Sphinx with autodoc over the docstrings and the docs/
pages, warnings as errors, as `make docs` runs it; every public name the issue lists has its
entry."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PUBLIC = ["sgi_drake.gfo.add_grasp_force_optimization", "sgi_drake.gfo.GfoSolver",
          "sgi_drake.sensitivities.sensitivity", "sgi_drake.sgi.Sgi", "sgi_drake.sgi.run_sgi",
          "sgi_drake.systems.SgiController", "sgi_drake.systems.build_sgi_diagram",
          "sgi_drake.hold.hold_check", "sgi_drake.hold.hold_check_directions",
          "sgi_drake.objects.spec.ObjectSpec", "sgi_drake.objects.spec.build_object",
          "sgi_drake.hands.description.load_hand", "sgi_drake.hands.kinematics.HandKinematics",
          "sgi_drake.batch.run_batch", "sgi_drake.grasp_search.find_initial_grasps"]


def test_make_docs_builds_without_warnings_and_covers_the_public_api(tmp_path):
    out = tmp_path / "docs"
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-E", "-W", "--keep-going", "-q", "-b", "html",
                           str(ROOT / "docs"), str(out)], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "index.html").is_file()
    api = (out / "api.html").read_text()
    missing = [name for name in PUBLIC if f'id="{name}"' not in api]
    assert not missing, missing
    for page in ("paper", "gfo", "objects", "hands", "systems", "hold", "batch", "architecture"):
        assert (out / f"{page}.html").is_file(), page
