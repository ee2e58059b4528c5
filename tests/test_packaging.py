"""A non-editable install works outside the repository: models, scenarios and schemas ship
in the wheel, and nothing reads a path relative to the working directory."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

import sgi_drake

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """`python -m build` of this checkout (the sdist, then the wheel built from that sdist), the
    wheel unpacked into its own site folder (the dependencies come from the test environment)."""
    tmp = tmp_path_factory.mktemp("dist")
    build = subprocess.run([sys.executable, "-m", "build", "--outdir", str(tmp), str(ROOT)],
                           capture_output=True, text=True, timeout=900)
    assert build.returncode == 0, build.stderr[-2000:]
    (sdist,) = tmp.glob("sgi_drake-*.tar.gz")
    (wheel,) = tmp.glob("sgi_drake-*.whl")
    assert wheel.name.startswith(f"sgi_drake-{sgi_drake.__version__}-"), wheel.name
    top = f"sgi_drake-{sgi_drake.__version__}/"
    sources = set(tarfile.open(sdist).getnames())
    for required in ("pyproject.toml", "README.md", "models/sdf/dlr_hit_hand_ii.sdf",
                     "diagrams/cylinder.yaml", "sgi_drake/schemas/summary.schema.json"):
        assert top + required in sources, required
    names = zipfile.ZipFile(wheel).namelist()
    for required in ("sgi_drake/data/models/package.xml", "sgi_drake/data/models/sdf/dlr_hit_hand_ii.sdf",
                     "sgi_drake/data/diagrams/cylinder.yaml", "sgi_drake/schemas/summary.schema.json",
                     "sgi_drake/cli/__main__.py"):
        assert required in names
    assert [n for n in names if n.startswith("sgi_drake/kernels/") and n.endswith("/manifest.json")]
    assert not [n for n in names if "__pycache__" in n], "compiled caches leaked into the wheel"
    site = tmp / "site"
    install = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target",
                              str(site), str(wheel)], capture_output=True, text=True, timeout=600)
    assert install.returncode == 0, install.stderr[-2000:]
    return site


def _run(site: Path, cwd: Path, *args):
    env = {**os.environ, "PYTHONPATH": str(site)}
    env.pop("SGI_DRAKE_MODELS", None)
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600)


def test_installed_package_runs_outside_the_checkout(installed, tmp_path):
    probe = _run(installed, tmp_path, "-c",
                 "import sgi_drake, sgi_drake.models as m, sgi_drake.resources as r; "
                 "print(sgi_drake.__file__); print(m.models_dir()); print(r.diagrams_dir())")
    assert probe.returncode == 0, probe.stderr
    module, models, diagrams = probe.stdout.split()
    for path in (module, models, diagrams):
        assert path.startswith(str(installed)), path  # not the checkout
    scenario = Path(diagrams) / "cylinder.yaml"
    run = _run(installed, tmp_path, "-m", "sgi_drake.cli", "run", str(scenario), "--max-iterations", "2",
               "--quiet")
    assert run.returncode == 0, run.stderr
    summary = json.loads((tmp_path / "results" / "cylinder" / "summary.json").read_text())
    assert summary["iterations"] == 2
    diagram = _run(installed, tmp_path, "-m", "sgi_drake.cli", "diagram", "--out", str(tmp_path / "d"))
    assert diagram.returncode == 0, diagram.stderr
    assert list(tmp_path.glob("d.*")), diagram.stdout
