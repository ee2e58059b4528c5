"""Sensitivity speed: one full evaluation (all 16 parameters, cylinder) by KKT/IK
differentiation, beside central finite differences of re-solved GFO and IK.

Run: ``.venv/bin/python benchmarks/sensitivity_speed.py [--n 50] [--scenario diagrams/cylinder.yaml]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from sgi_drake.scenario import load_scenario
from sgi_drake.sensitivities import sensitivity_at

ROOT = Path(__file__).resolve().parents[1]


def finite_differences(problem, p, q, h=1e-5):
    dz = np.zeros(p.size)
    for j in range(p.size):
        e = np.zeros(p.size)
        e[j] = h
        dz[j] = (problem.evaluate(p + e, q).z - problem.evaluate(p - e, q).z) / (2 * h)
    return dz


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=50)
    parser.add_argument("--scenario", default=str(ROOT / "diagrams" / "cylinder.yaml"))
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    problem = scenario.problem()
    rng = np.random.default_rng(0)
    points = []
    while len(points) < args.n:
        p = scenario.initial_parameters + rng.normal(size=16) * scenario.epsilon
        try:
            points.append(problem.evaluate(p))
        except Exception:
            continue
    ours, fd_times, errors = [], [], []
    for ev in points:
        t0 = time.perf_counter()
        s = sensitivity_at(problem, ev)
        ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        fd = finite_differences(problem, ev.p, ev.q)
        fd_times.append(time.perf_counter() - t0)
        errors.append(np.abs(s.dz_dp - fd).max() / np.abs(fd).max())
    t0 = time.perf_counter()
    for ev in points:
        problem.evaluate(ev.p, ev.q)
    evaluation = (time.perf_counter() - t0) / len(points)
    ours, fd_times = np.array(ours) * 1e3, np.array(fd_times) * 1e3
    print(f"scenario {scenario.name}, {len(points)} perturbed grasps")
    print(f"evaluation (GFO + IK + M, Q), for reference: {evaluation * 1e3:.2f} ms")
    print(f"sensitivity (KKT + IK implicit function): median {np.median(ours):.2f} ms, "
          f"p95 {np.percentile(ours, 95):.2f} ms")
    print(f"central finite differences (32 re-solves):  median {np.median(fd_times):.2f} ms "
          f"({np.median(fd_times) / np.median(ours):.0f}x slower)")
    print(f"max relative difference of dz/dp, ours vs FD (h = 1e-5): {max(errors):.2e}")


if __name__ == "__main__":
    main()
