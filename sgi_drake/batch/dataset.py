"""The batch's dataset in DIR: one part file per finished job, merged into grasps.jsonl,
grasps.parquet and summary.md (with plots).

``DIR/parts/<job_id>.json`` is written atomically the moment a job finishes, so a killed
batch loses only the jobs in flight and ``--resume`` runs the jobs without a part. The merged
files are rewritten (atomically) from all the parts at the end of every batch. The row schema
is ``sgi_drake/schemas/grasp_row.schema.json`` (``schema_version`` 1.0).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from ..report import atomic_write

PARTS = "parts"
# Columns of grasps.parquet, in order: (name, kind) with kind one of str, int, float, bool,
# floats (a list of floats), bools, strs, float_lists (a list of 3-vectors).
_GRASP = [
    ("p", "floats"),
    ("q", "floats"),
    ("X_OH", "floats"),
    ("contact_points", "floats"),
    ("contact_normals", "floats"),
    ("forces", "floats"),
    ("F", "float"),
    ("inv_manipulability", "float"),
    ("joint_limit_measure", "float"),
    ("z", "float"),
    ("max_torque_ratio", "float"),
]
COLUMNS = (
    [
        ("schema_version", "str"),
        ("job_id", "str"),
        ("object", "str"),
        ("object_file", "str"),
        ("object_sha256", "str"),
        ("mass_properties", "mass_properties"),
        ("hand", "str"),
        ("fingers", "strs"),
        ("seed", "int"),
        ("mode", "str"),
        ("status", "str"),
        ("error", "str"),
        ("termination", "str"),
        ("iterations", "int"),
        ("init_attempt", "int"),
    ]
    + [(f"{g}_{name}", kind) for g in ("initial", "final") for name, kind in _GRASP]
    + [
        ("held", "bool"),
        ("hold_held", "bools"),
        ("hold_gravity", "float_lists"),
        ("hold_drift_m", "floats"),
        ("hold_rotation_deg", "floats"),
        ("time_init_s", "float"),
        ("time_sgi_s", "float"),
        ("time_hold_s", "float"),
        ("time_total_s", "float"),
        ("worker", "str"),
    ]
)


def part_path(out: Path, job_id: str) -> Path:
    return Path(out) / PARTS / f"{job_id}.json"


def write_part(out: Path, row: dict) -> None:
    atomic_write(part_path(out, row["job_id"]), json.dumps(_plain(row), allow_nan=False))


def finished(out: Path) -> set:
    """The job ids with a part file (done, ok or failed)."""
    folder = Path(out) / PARTS
    return {p.stem for p in folder.glob("*.json")} if folder.is_dir() else set()


def read_parts(out: Path, job_ids) -> list[dict]:
    return [json.loads(part_path(out, j).read_text()) for j in job_ids if part_path(out, j).is_file()]


def _plain(value):
    """JSON-safe: non-finite floats become None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def arrow_schema():
    import pyarrow as pa

    kinds = {
        "str": pa.string(),
        "int": pa.int64(),
        "float": pa.float64(),
        "bool": pa.bool_(),
        "floats": pa.list_(pa.float64()),
        "bools": pa.list_(pa.bool_()),
        "strs": pa.list_(pa.string()),
        "float_lists": pa.list_(pa.list_(pa.float64())),
        "mass_properties": pa.struct([("mass", pa.float64()), ("com", pa.list_(pa.float64())),
                                      ("inertia", pa.list_(pa.float64())), ("source", pa.string())]),
    }
    return pa.schema(
        [(name, kinds[kind]) for name, kind in COLUMNS],
        metadata={"schema_version": "1.0", "schema": "sgi_drake/schemas/grasp_row.schema.json"},
    )


def write_dataset(out: Path, rows: list[dict]) -> None:
    """grasps.jsonl and grasps.parquet from ``rows`` (atomically)."""
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    names = [name for name, _ in COLUMNS]
    rows = [{name: _plain(row.get(name)) for name in names} for row in rows]
    atomic_write(Path(out) / "grasps.jsonl", "".join(json.dumps(r, allow_nan=False) + "\n" for r in rows))
    table = pa.Table.from_pylist(rows, schema=arrow_schema())
    buffer = io.BytesIO()
    pq.write_table(table, buffer)
    atomic_write(Path(out) / "grasps.parquet", buffer.getvalue())


def _rate(num: int, den: int) -> str:
    return f"{num}/{den} ({100 * num / den:.0f} %)" if den else "0/0"


def diversity(rows: list[dict]) -> tuple[float, float] | None:
    """How different one object's final grasps are: (the mean over pairs of grasps of their
    fingers' mean contact distance [m], in O; the joints' mean standard deviation across the
    grasps [rad], DexGraspNet's joint-angle spread), or None with fewer than two grasps."""
    import numpy as np

    if len(rows) < 2:
        return None
    points = np.array([np.reshape(r["final_contact_points"], (-1, 3)) for r in rows])
    apart = np.linalg.norm(points[:, None] - points[None], axis=3).mean(axis=2)  # (g, g)
    pairs = np.triu_indices(len(rows), 1)
    q = np.array([r["final_q"] for r in rows])
    return float(apart[pairs].mean()), float(q.std(axis=0).mean())


def write_summary(out: Path, rows: list[dict], stats: dict) -> None:
    """summary.md and its plots (z reduction, F against the weight, hold success per object)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    out = Path(out)
    ok = [r for r in rows if r["status"] == "ok"]
    checked = [r for r in ok if r.get("held") is not None]
    held = [r for r in checked if r["held"]]
    lines = [
        "# Batch summary",
        "",
        f"Manifest `{stats['manifest']}`; engine {stats['engine']} with {stats['workers']} worker(s); "
        f"{stats['wall_time_s']:.1f} s wall for the {stats['ran']} job(s) this run "
        f"({stats['resumed']} already done).",
        "",
        "| | |",
        "|---|---|",
        f"| jobs | {len(rows)} |",
        f"| ok (init + SGI ran) | {_rate(len(ok), len(rows))} |",
        f"| held (every gravity direction) | {_rate(len(held), len(checked))} of the checked |",
        f"| failed | {len(rows) - len(ok)} |",
    ]
    if stats["ran"] and stats["wall_time_s"] > 0:
        lines += [
            f"| throughput | {stats['ran'] / stats['wall_time_s']:.4f} jobs/s, "
            f"{stats['ok_this_run'] / stats['wall_time_s']:.4f} grasps/s (ok), "
            f"{stats['held_this_run'] / stats['wall_time_s']:.4f} validated grasps/s |"
        ]
    if ok:
        reduction = np.array([1 - r["final_z"] / r["initial_z"] for r in ok])
        lines += [
            f"| z reduction (median, min–max) | {100 * np.median(reduction):.1f} % "
            f"({100 * reduction.min():.1f}–{100 * reduction.max():.1f} %) |",
            "| mean time per job: init / SGI / hold | "
            + " / ".join(f"{np.mean([r[k] for r in ok]):.1f}" for k in ("time_init_s", "time_sgi_s",
                                                                         "time_hold_s"))
            + " s |",
        ]
    lines += ["", "| object | jobs | ok | held | median z reduction "
              "| diversity: contacts apart, joint spread |", "|---|---|---|---|---|---|"]
    objects = sorted({r["object"] for r in rows})
    for name in objects:
        mine = [r for r in rows if r["object"] == name]
        mine_ok = [r for r in mine if r["status"] == "ok"]
        mine_checked = [r for r in mine_ok if r.get("held") is not None]
        mine_held = [r for r in mine_checked if r["held"]]
        red = (
            f"{100 * np.median([1 - r['final_z'] / r['initial_z'] for r in mine_ok]):.1f} %"
            if mine_ok
            else "–"
        )
        spread = diversity(mine_ok)
        shown = "–" if spread is None else f"{spread[0] * 1e3:.1f} mm, {np.degrees(spread[1]):.1f}°"
        lines.append(
            f"| {name} | {len(mine)} | {len(mine_ok)} | {_rate(len(mine_held), len(mine_checked))} | {red} "
            f"| {shown} |"
        )
    lines += ["", "Diversity, per object over its ok grasps (final): the mean over pairs of grasps of the "
              "distance between the same finger's contacts, averaged over the fingers (in O), and the "
              "joints' standard deviation across the grasps, averaged over the joints."]
    failures: dict = {}
    for r in rows:
        if r["status"] != "ok":
            kind = r["error"].split(":")[0] + (
                ": " + r["error"].split(":")[1].strip()[:60] if ":" in r["error"] else ""
            )
            failures[kind] = failures.get(kind, 0) + 1
    if failures:
        lines += ["", "Failures:", ""] + [
            f"- {n}× {kind}" for kind, n in sorted(failures.items(), key=lambda kv: -kv[1])
        ]
    lines += [
        "",
        "Plots: `z_reduction.png`, `force_vs_weight.png`, `hold_per_object.png`. Rows: `grasps.parquet`, "
        "`grasps.jsonl` (schema `sgi_drake/schemas/grasp_row.schema.json`).",
        "",
    ]
    atomic_write(out / "summary.md", "\n".join(lines))

    def save(fig, name):
        import io

        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=100)
        plt.close(fig)
        atomic_write(out / name, buffer.getvalue())

    fig, ax = plt.subplots(figsize=(5, 3.5))
    if ok:
        ax.hist([100 * (1 - r["final_z"] / r["initial_z"]) for r in ok], bins=20)
    ax.set_xlabel("z reduction by SGI [%]")
    ax.set_ylabel("grasps")
    save(fig, "z_reduction.png")
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for key, label in (("initial_F", "initial"), ("final_F", "final")):
        weights = [_weight(r) for r in ok]
        ax.scatter(weights, [r[key] for r in ok], s=10, label=label)
    ax.set_xlabel("object weight m·g [N]")
    ax.set_ylabel("F = ‖fn‖ [N]")
    ax.legend()
    save(fig, "force_vs_weight.png")
    fig, ax = plt.subplots(figsize=(max(4, 0.6 * len(objects) + 2), 3.5))
    rates = []
    for name in objects:
        mine = [r for r in ok if r["object"] == name and r.get("held") is not None]
        rates.append(100 * sum(r["held"] for r in mine) / len(mine) if mine else 0.0)
    ax.bar(objects, rates)
    ax.set_ylabel("held in every direction [%]")
    ax.tick_params(axis="x", rotation=45)
    fig.tight_layout()
    save(fig, "hold_per_object.png")


def _weight(row) -> float:
    """m·g [N] of the row's object, from its resultant force: ‖Σ f‖ balances the weight."""
    import numpy as np

    f = np.reshape(row["initial_forces"], (-1, 3))
    return float(np.linalg.norm(f.sum(axis=0)))
