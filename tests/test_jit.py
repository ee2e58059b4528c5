"""The shipped kernel cache (#25): built from the kernels' current sources, and a new process
with an empty numba cache loads every kernel it runs from it instead of compiling."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sgi_drake import jit

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import build_kernel_cache  # noqa: E402

# What the fresh process runs (cold and warm GFO through SGI, the sensitivities, mesh charts),
# then prints every kernel's compilations (cache misses) and cache hits.
PROBE = """
import sgi_drake.gfo_ipm, sgi_drake.kkt_compiled, sgi_drake.objects.mesh as mesh  # before numba
import sgi_drake.hands.chains, sgi_drake.collision
import json, numba
from sgi_drake.scenario import load_scenario
from sgi_drake.sensitivities import sensitivity
from sgi_drake.sgi import Sgi
for name in ("diagrams/cylinder.yaml", "diagrams/bottle.yaml"):
    scenario = load_scenario(name)
    scenario.sgi.max_iterations = 2
    Sgi(scenario, "corrected").run()
cylinder = load_scenario("diagrams/cylinder.yaml")
sensitivity(cylinder, cylinder.initial_parameters)
out = {}
for module in (sgi_drake.gfo_ipm, sgi_drake.kkt_compiled, mesh, sgi_drake.hands.chains, sgi_drake.collision):
    for key, value in vars(module).items():
        if isinstance(value, numba.core.registry.CPUDispatcher) and value.__module__ == module.__name__:
            misses, hits = value.stats.cache_misses, value.stats.cache_hits
            out[f"{module.__name__}.{key}"] = [sum(misses.values()), sum(hits.values())]
print(json.dumps({"kernels": out, "cpu": numba.config.CPU_NAME}))
"""


def test_the_shipped_cache_is_built_from_these_sources():
    manifest = sorted(jit.SHIPPED.glob("*/manifest.json"))
    assert len(manifest) == 1, f"one shipped cache expected in {jit.SHIPPED}: run `make kernels`"
    built = json.loads(manifest[0].read_text())
    assert built["sources"] == build_kernel_cache.sources(), (
        "a kernel's source changed since the shipped cache was built: run `make kernels`")
    assert built["cpu"] == "generic"
    for name, digest in built["sources"].items():
        assert hashlib.sha256((ROOT / name).read_bytes()).hexdigest() == digest


def test_a_fresh_process_loads_every_kernel_it_runs_from_the_shipped_cache(tmp_path):
    if not jit.shipped_dir().is_dir():
        pytest.skip(f"no shipped cache for this numba, Python and machine ({jit.shipped_dir().name})")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "empty")}
    env.pop("NUMBA_CPU_NAME", None)
    done = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.splitlines()[-1])
    assert report["cpu"] == "generic"  # sgi_drake.jit chose it before numba was imported
    kernels = report["kernels"]
    compiled = {name: misses for name, (misses, _) in kernels.items() if misses}
    assert compiled == {}, "compiled instead of loaded"
    loaded = [name for name, (_, hits) in kernels.items() if hits]
    # The probe ran the interior point, the polish, the mesh charts and the finger chains: all
    # from the cache.
    for name in ("sgi_drake.gfo_ipm.ipm_solve", "sgi_drake.kkt_compiled.polish_and_check",
                 "sgi_drake.objects.mesh._local_chart", "sgi_drake.hands.chains._forward",
                 "sgi_drake.hands.chains._newton_ik", "sgi_drake.hands.chains._jacobian_derivative",
                 "sgi_drake.kkt_compiled.sensitivity", "sgi_drake.kkt_compiled.warm_newton",
                 "sgi_drake.collision._capsule_distances"):
        assert name in loaded, (name, sorted(loaded))
    assert list((tmp_path / "empty").rglob("*.nbi")), "nothing was seeded into numba's cache folder"
