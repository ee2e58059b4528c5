"""SGI speed: time per iteration (median, p95) and per whole run, both scenarios and modes.

Run: ``.venv/bin/python benchmarks/sgi_speed.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sgi_drake.scenario import load_scenario
from sgi_drake.sgi import Sgi

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    print(f"{'scenario':10s} {'mode':10s} {'iterations':>10s} {'termination':>14s} "
          f"{'median ms/it':>13s} {'p95 ms/it':>10s} {'run s':>7s} {'z0':>7s} {'z':>7s}")
    for name in ("cylinder", "sphere"):
        for mode in ("corrected", "paper"):
            scenario = load_scenario(ROOT / "diagrams" / f"{name}.yaml")
            scenario.problem()  # build the models outside the timing
            result = Sgi(scenario, mode).run()
            times = np.array([r.wall_time_s for r in result.records[1:]]) * 1e3
            med = np.median(times) if times.size else float("nan")
            p95 = np.percentile(times, 95) if times.size else float("nan")
            print(f"{name:10s} {mode:10s} {result.iterations:10d} {result.termination:>14s} "
                  f"{med:13.2f} {p95:10.2f} {result.wall_time_s:7.2f} "
                  f"{result.initial.z:7.4f} {result.final.z:7.4f}")


if __name__ == "__main__":
    main()
