"""Build the numba cache that ships in the package (``sgi_drake/kernels/<tag>/``, see
``sgi_drake.jit``): run the commands a user runs first in a fresh numba cache, compiled for
the generic CPU, and keep what they compiled, with a manifest of the sources it was built from.

Run it after changing a kernel (``sgi_drake/kkt_compiled.py``, ``gfo_ipm.py``,
``objects/mesh.py``, ``objects/point_cloud.py``, ``hands/chains.py``, ``collision.py``,
``sensitivities.py``, ``grasp.py``, ``objects/height_fields.py``) or
upgrading numba: ``make kernels`` (``tests/test_jit.py`` fails on a stale cache). Takes
~1–2.5 min on a 2-core machine.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# What compiles every kernel and signature a user meets: SGI on analytic and mesh objects in
# both modes, the sensitivities, the GFO command, the hold check and init.
COMMANDS = [
    ["run", "diagrams/cylinder.yaml", "--max-iterations", "3"],
    ["run", "diagrams/sphere.yaml", "--mode", "paper", "--max-iterations", "3"],
    ["run", "diagrams/bottle.yaml", "--max-iterations", "3"],
    ["run", "diagrams/cylinder_cloud.yaml", "--max-iterations", "3"],
    ["sensitivity", "diagrams/cylinder.yaml"],
    ["hold", "diagrams/sphere_three.yaml", "--duration", "0.05"],
    ["init", "diagrams/objects/ellipsoid.yaml", "--attempts", "2"],
    # a mesh's exact distances: a coarse one searched whole, a fine one through its tree
    ["init", "tests/data/robosuite/bread.yaml", "--attempts", "1"],
    ["init", "diagrams/objects/bottle.yaml", "--attempts", "1"],
]


def sources() -> dict[str, str]:
    """sha256 of every module that holds kernels."""
    files = ["sgi_drake/kkt_compiled.py", "sgi_drake/gfo_ipm.py", "sgi_drake/objects/mesh.py",
             "sgi_drake/objects/point_cloud.py", "sgi_drake/hands/chains.py", "sgi_drake/collision.py",
             "sgi_drake/sensitivities.py", "sgi_drake/grasp.py", "sgi_drake/objects/height_fields.py"]
    return {f: hashlib.sha256((ROOT / f).read_bytes()).hexdigest() for f in files}


def main() -> None:
    import numba

    from sgi_drake.jit import SHIPPED, shipped_dir

    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba"), "NUMBA_CPU_NAME": "generic"}
        for command in COMMANDS:
            out = Path(tmp) / "out" / command[0]
            args = [sys.executable, "-m", "sgi_drake.cli", *command]
            if command[0] in ("run", "init"):
                args += ["--out", str(out) + (".yaml" if command[0] == "init" else "")]
            print("$ sgi-drake", " ".join(command), flush=True)
            done = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True)
            if done.returncode not in (0, 3):
                sys.exit(f"sgi-drake {' '.join(command)}: exit {done.returncode}\n{done.stderr[-2000:]}")
        files = sorted(Path(tmp, "numba").rglob("*.nb[ic]"))
        target = shipped_dir()
        shutil.rmtree(SHIPPED, ignore_errors=True)  # old tags: other sources or numba versions
        target.mkdir(parents=True)
        for f in files:
            shutil.copyfile(f, target / f.name)
    manifest = {"numba": numba.__version__, "python": platform.python_version(),
                "machine": platform.machine(), "cpu": "generic", "sources": sources(), "files": len(files),
                "bytes": sum(f.stat().st_size for f in target.iterdir())}
    (target / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    print(f"{len(files)} files, {manifest['bytes'] / 1e6:.1f} MB in {target.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
