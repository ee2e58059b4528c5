"""The grasp set of the hold check's verdict study (bench_hold.py): distinct grasps from
``init``'s search without its hold check (``find_initial_grasps(hold=False)``: every static
check, no simulation), per object and hand, written as scenarios to a JSON list.

    python benchmarks/hold_grasp_set.py [--out benchmarks/hold_grasps.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "robosuite"
# (row, object file, hand, fingers, grasps)
SETS = [
    ("sphere (paper)", ROOT / "diagrams" / "sphere.yaml", None, None, 25),
    ("cylinder (paper)", ROOT / "diagrams" / "cylinder.yaml", None, None, 20),
    ("ellipsoid", ROOT / "diagrams" / "objects" / "ellipsoid.yaml", None, None, 15),
    ("rounded box", ROOT / "diagrams" / "objects" / "rounded_box.yaml", None, None, 15),
    ("bottle (mesh)", ROOT / "diagrams" / "objects" / "bottle.yaml", None, None, 10),
    ("robosuite lemon", DATA / "lemon.yaml", None, None, 10),
    ("sphere, 3 fingers", ROOT / "diagrams" / "sphere.yaml", None, "thumb,index,middle", 10),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "hold_grasps.json")
    parser.add_argument("--scale", type=float, default=1.0, help="multiply every set's count")
    args = parser.parse_args()
    import sgi_drake.grasp_search as gs
    from sgi_drake.scenario import load_object_file

    grasps = []
    for row, path, hand, fingers, count in SETS:
        spec, block, gravity = load_object_file(path)
        t0 = time.perf_counter()
        count = max(1, round(count * args.scale))
        found, tally = gs.find_initial_grasps(spec, block, 0, gravity, count=count, attempts=20 * count,
                                              time_limit=3600, hand=hand,
                                              fingers=fingers.split(",") if fingers else None, hold=False)
        print(f"{row}: {len(found)} grasps in {time.perf_counter() - t0:.1f} s ({tally[:160]})", flush=True)
        grasps += [{"set": row, "scenario": data} for _, data in found]
    with tempfile.NamedTemporaryFile("w", dir=args.out.parent, delete=False, suffix=".tmp") as f:
        json.dump(grasps, f, separators=(",", ":"))
    os.replace(f.name, args.out)
    print(f"wrote {len(grasps)} grasps to {args.out}")


if __name__ == "__main__":
    sys.exit(main())
