"""SGI on point clouds (#24): per object, the same initial grasp improved by corrected SGI on
(a) the exact object, (b) a full cloud of 20 000 points (isotropic Gaussian noise, σ = 0.5
and 1 mm per coordinate, normals estimated), (c) what 3 simulated depth cameras see and (d)
what 1 camera sees (a partial view), both with 0.5 mm depth noise along the rays (cameras.py:
0.35 m away, 30° up or, every other one of 3, down, the ring starting at the azimuth the
grasp's contacts face). Then the final grasp is carried to the true object
(``Scenario.with_grasp``): its z there, the contacts' largest distance from the true surface,
and the hold check of it on the true object (planned gravity, 2 s).

    python benchmarks/point_clouds.py [--objects cylinder,sphere] [--update]

Writes results/bench/point_clouds.{json,md}; ``--update`` also benchmarks/point_clouds.{json,md}
(the README's table). Objects: the paper's cylinder and sphere, the project's bottle and rock
meshes, robosuite's lemon (benchmarks/scenarios/lemon.yaml, from ``sgi-drake init --seed 1``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OBJECTS = {
    "cylinder": ROOT / "diagrams" / "cylinder.yaml",
    "sphere": ROOT / "diagrams" / "sphere.yaml",
    "bottle": ROOT / "diagrams" / "bottle.yaml",
    "rock": ROOT / "diagrams" / "rock.yaml",
    "lemon (robosuite)": ROOT / "benchmarks" / "scenarios" / "lemon.yaml",
}
CONDITIONS = ("exact", "cloud σ 0.5 mm", "cloud σ 1 mm", "3 cameras", "1 camera")
POINTS, SEED = 20_000, 24


def _cloud(condition: str, exact, start, folder: Path) -> Path | None:
    """The cloud file of ``condition`` (None: the exact object)."""
    import numpy as np

    from sgi_drake.cameras import CameraSettings, camera_cloud, facing_azimuth
    from sgi_drake.objects.point_cloud import sample_cloud, write_cloud

    obj = exact.object_model()
    if condition == "exact":
        return None
    if condition.startswith("cloud"):
        sigma = 5e-4 if "0.5" in condition else 1e-3
        points, _ = sample_cloud(obj, POINTS, sigma=sigma, seed=SEED)
        return write_cloud(folder / f"{exact.name}_sigma{sigma * 1e3:g}.ply", points)
    count = int(condition.split()[0])
    settings = CameraSettings(count=count, noise=5e-4, azimuth=facing_azimuth(start.R_OC[:, :, 2]), seed=SEED)
    points, normals = camera_cloud(obj, settings)
    assert np.all(np.isfinite(normals))
    return write_cloud(folder / f"{exact.name}_cameras{count}.ply", points, normals)


def run_row(name: str, condition: str, folder: Path) -> dict:
    from sgi_drake.evaluation import evaluate
    from sgi_drake.hold import hold_check
    from sgi_drake.objects.spec import cloud_spec
    from sgi_drake.scenario import load_scenario
    from sgi_drake.sgi import Sgi
    from sgi_drake.systems import on_true_object

    exact = load_scenario(OBJECTS[name])
    start = evaluate(exact)
    row = {"object": name, "condition": condition}
    t = time.perf_counter()
    try:
        cloud = _cloud(condition, exact, start, folder)
        if cloud is None:
            scenario = exact
        else:
            spec = cloud_spec(cloud, exact.object.mass, exact.object.friction)
            scenario = exact.with_grasp(start, spec, name=f"{exact.name}_cloud")
            built = scenario.object_model()
            row.update(
                points=len(built.surface.points),
                noise_mm=built.surface.noise * 1e3,
                fit_radius_mm=built.surface.radius * 1e3,
            )
        row["prepare_s"] = time.perf_counter() - t
        result = Sgi(scenario, "corrected").run()
    except (ValueError, RuntimeError) as err:  # a cloud SGI cannot start on: the reason is the result
        message = str(err).replace(f"{folder}/", "")
        row.update(refused=f"{type(err).__name__}: {message}"[:300], prepare_s=time.perf_counter() - t)
        return row
    final = result.final
    true, ev_true, distance = on_true_object(exact, final)
    hold = hold_check(true, ev_true, grasp="initial")
    row.update(
        iterations=result.iterations,
        termination=result.termination,
        z_initial=result.initial.z,
        z_final=final.z,
        z_true=ev_true.z,
        contact_distance_mm=distance * 1e3,
        held=hold.held,
        hold_drift_mm=hold.translation_drift_m * 1e3,
        sgi_s=result.wall_time_s,
    )
    return row


def _markdown(rows: list[dict]) -> str:
    lines = [
        "# SGI on point clouds (#24)",
        "",
        "Made by `python benchmarks/point_clouds.py --update`. The same initial grasp per object, improved "
        "by corrected SGI on the exact object, on a full cloud (20 000 points, isotropic noise σ per "
        "coordinate, normals estimated), and on what 3 or 1 simulated depth cameras see (0.5 mm depth noise "
        "along the rays); the final grasp then carried to the true object: its z there, the contacts' "
        "largest "
        "distance from the true surface, and the hold check on the true object (planned gravity, 2 s).",
        "",
        "| object | condition | points | noise est. [mm] | fit radius [mm] | SGI | z initial → final (cloud) "
        "| z on the true object | contacts off the true surface [mm] | held (true object) |",
        "|---|---|---:|---:|---:|---|---|---:|---:|---|",
    ]
    for r in rows:
        points = f"{r['points']:,}" if "points" in r else "—"
        noise = f"{r['noise_mm']:.3g}" if "noise_mm" in r else "—"
        radius = f"{r['fit_radius_mm']:.3g}" if "fit_radius_mm" in r else "—"
        if "refused" in r:
            lines.append(
                f"| {r['object']} | {r['condition']} | {points} | {noise} | {radius} | refused: "
                f"{r['refused'].replace('|', '/')} | | | | |"
            )
            continue
        lines.append(
            f"| {r['object']} | {r['condition']} | {points} | {noise} | {radius} | {r['termination']}, "
            f"{r['iterations']} it. | {r['z_initial']:.4f} → {r['z_final']:.4f} | {r['z_true']:.4f} | "
            f"{r['contact_distance_mm']:.3f} | {'yes' if r['held'] else 'no'} "
            f"({r['hold_drift_mm']:.2f} mm) |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--objects", help="comma-separated names (default: all)")
    parser.add_argument("--update", action="store_true", help="also write benchmarks/point_clouds.{json,md}")
    args = parser.parse_args()
    names = args.objects.split(",") if args.objects else list(OBJECTS)
    unknown = set(names) - set(OBJECTS)
    if unknown:
        sys.exit(f"--objects: unknown {sorted(unknown)}; known: {', '.join(OBJECTS)}")
    out = ROOT / "results" / "bench"
    folder = out / "clouds"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    rows = []
    for name in names:
        for condition in CONDITIONS:
            t = time.perf_counter()
            row = run_row(name, condition, folder)
            row["wall_s"] = time.perf_counter() - t
            print(json.dumps(row), flush=True)
            rows.append(row)
    text = _markdown(rows)
    (out / "point_clouds.json").write_text(json.dumps(rows, indent=1) + "\n")
    (out / "point_clouds.md").write_text(text)
    if args.update:
        (ROOT / "benchmarks" / "point_clouds.json").write_text(json.dumps(rows, indent=1) + "\n")
        (ROOT / "benchmarks" / "point_clouds.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
