"""Smoke test of `benchmarks/run.py --quick`: it runs and its JSON has the documented schema
(the timings themselves are not checked here)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_quick_benchmark_schema(tmp_path):
    out = tmp_path / "bench.json"
    command = [sys.executable, str(ROOT / "benchmarks" / "run.py"), "--quick", "--json", str(out),
               "--out", str(tmp_path)]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads(out.read_text())
    assert set(results) >= {"quick", "machine", "gfo", "sensitivity", "sgi", "sgi_phases", "sgi_command",
                            "scaling", "black_box", "targets"}
    assert results["quick"] is True
    for method in results["gfo"].values():
        assert set(method) >= {"median_us", "p95_us", "median_rel_error_F", "max_rel_error_F",
                               "max_equilibrium_residual"}
        assert method["median_us"] > 0
    assert {"ours", "finite_differences", "speedup", "max_rel_error"} <= set(results["sensitivity"])
    assert set(results["sgi"]) == {"cylinder/corrected", "cylinder/paper", "sphere/corrected", "sphere/paper",
                                   "bottle/corrected"}
    for run in results["sgi"].values():  # each run's ratio to a yardstick timed beside it
        assert run["runs"] == 5 and run["yardstick_ms"] > 0
        assert 0.1 * run["per_iteration_ms"] / run["yardstick_ms"] < run["over_cvxpy"] \
            < 10 * run["per_iteration_ms"] / run["yardstick_ms"]
    for name in ("cylinder", "bottle"):  # the split by phase adds up to the iteration
        phases = results["sgi_phases"][name]
        assert set(phases["phases_ms"]) == {"clearance", "sensitivity", "trial_evaluation", "rest"}
        assert sum(phases["phases_ms"].values()) == pytest.approx(phases["per_iteration_ms"], rel=1e-9)
        assert min(phases["phases_ms"][k] for k in ("clearance", "sensitivity", "trial_evaluation")) > 0
    command = results["sgi_command"]
    assert command["command_median_s"] > command["in_process_with_models_median_s"] > 0
    for n in ("3", "5", "8", "12", "20"):
        assert {"gfo", "gfo_sensitivity"} <= set(results["scaling"][n])
    assert "gfo_growth_exponent" in results["scaling"]
    assert {"SGI corrected", "scipy Nelder-Mead", "scipy differential evolution"} <= set(results["black_box"])
    for target in results["targets"].values():
        assert set(target) == {"goal", "measured", "met"}
    assert (tmp_path / "results.md").read_text().startswith("# Benchmarks (quick run)")
    assert (tmp_path / "scaling.png").read_bytes()[:4] == b"\x89PNG"
