"""GFO solve time: our reused Drake program, a cold program, and cvxpy + Clarabel.

Run: ``.venv/bin/python benchmarks/gfo_speed.py [--n 200]``. Each method solves the
same perturbed 5-contact cylinder grasps; medians and 95th percentiles in µs, and the
largest relative difference of F against the reused program's polished answer.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sgi_drake.gfo import GfoSolver
from sgi_drake.grasp import external_wrench, grasp_matrix
from sgi_drake.surfaces import Cylinder, surface_frames

UV0 = np.array([[np.pi, 0.0], [0.25, 0.035], [0.05, 0.005], [-0.15, -0.025], [-0.35, -0.05]])


def perturbed_grasps(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    cylinder = Cylinder(0.03, 0.15)
    w = external_wrench(0.2, [0, 0, -9.81])
    for _ in range(n):
        uv = UV0 + rng.normal(scale=[0.05, 0.003], size=UV0.shape)
        yield grasp_matrix(*surface_frames(cylinder, uv)), w


def timed(fn, grasps):
    times, values = [], []
    for G, w in grasps:
        t0 = time.perf_counter()
        values.append(fn(G, w))
        times.append(time.perf_counter() - t0)
    return np.array(times) * 1e6, np.array(values)


def cvxpy_solver(nc: int, friction: float):
    import cvxpy as cp

    G = cp.Parameter((6, 3 * nc))
    w = cp.Parameter(6)
    f = cp.Variable((nc, 3))
    cons = [G @ cp.reshape(f, (3 * nc,), order="C") + w == 0]
    cons += [cp.SOC(friction * f[i, 2], f[i, :2]) for i in range(nc)]
    problem = cp.Problem(cp.Minimize(cp.norm(f[:, 2])), cons)

    def solve(G_value, w_value):
        G.value, w.value = G_value, w_value
        problem.solve(solver="CLARABEL")
        return problem.value

    return solve


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200)
    args = parser.parse_args()
    grasps = list(perturbed_grasps(args.n))
    reused = GfoSolver(5, 0.8)
    reused.solve(*grasps[0])  # warm up imports and solver set-up
    methods = {
        "drake+clarabel, reused program + polish": lambda G, w: reused.solve(G, w).F,
        "drake+clarabel, cold program + polish": lambda G, w: GfoSolver(5, 0.8).solve(G, w).F,
        "cvxpy+clarabel, DPP parameters re-solve": cvxpy_solver(5, 0.8),
    }
    reference = None
    print(f"{'method':45s} {'median µs':>10s} {'p95 µs':>10s} {'max rel err F':>14s}")
    for name, fn in methods.items():
        fn(*grasps[0])
        times, values = timed(fn, grasps)
        reference = values if reference is None else reference
        err = np.max(np.abs(values - reference) / reference)
        print(f"{name:45s} {np.median(times):10.0f} {np.percentile(times, 95):10.0f} {err:14.2e}")


if __name__ == "__main__":
    main()
