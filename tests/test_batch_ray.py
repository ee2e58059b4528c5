"""`sgi-drake batch --ray` (#16): a real Ray cluster (head + 2 worker nodes) against the
local pool, losing a node on the way. (Its own file, so that the suite's workers run it
beside the rest of tests/test_batch.py.)"""

from __future__ import annotations

import json
import time

import pytest
from conftest import run_cli
from test_batch import _job_fields, _manifest, _rows


def test_a_ray_cluster_gives_the_pool_results_and_loses_nothing_with_a_node(tmp_path):
    """A head and two worker nodes (one CPU each) on this machine; 6 jobs; one worker node
    removed after 2 rows: its job goes to the other actor, every row equals the pool's."""
    pytest.importorskip("ray", reason="the ray extra (pip install sgi-drake[ray]) is not installed")
    import threading

    import ray
    from ray.cluster_utils import Cluster

    from sgi_drake.batch import run_batch

    manifest = _manifest(tmp_path, count=6)
    pool = tmp_path / "pool"
    proc = run_cli("batch", manifest, "--out", pool, "--workers", 2, "--quiet", timeout=900)
    assert proc.returncode == 0, proc.stderr
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
    nodes = [cluster.add_node(num_cpus=1) for _ in range(2)]
    cluster.wait_for_nodes()
    out = tmp_path / "ray"
    removed = []

    def workers_and_rows():
        parts = [json.loads(p.read_text()) for p in (out / "parts").glob("*.json")]
        return {r["worker"] for r in parts}, len(parts)

    def remove_a_node():
        # Once both actors have a row (one may start seconds after the other on a busy
        # machine), so that both nodes ran jobs; the removed node's actor is then on its next.
        while len(workers_and_rows()[0]) < 2:
            time.sleep(0.1)
        cluster.remove_node(nodes[1])
        removed.append(workers_and_rows()[1])

    try:
        threading.Thread(target=remove_a_node, daemon=True).start()
        stats = run_batch(manifest, out, ray=cluster.address, progress=False)
        assert removed and removed[0] < 6 and stats["rows"] == 6
        resumed = run_batch(manifest, out, ray=cluster.address, resume=True, progress=False)
        assert resumed["ran"] == 0
    finally:
        ray.shutdown()
        cluster.shutdown()
    ray_rows, pool_rows = _rows(out), _rows(pool)
    assert {k: _job_fields(v) for k, v in ray_rows.items()} == {
        k: _job_fields(v) for k, v in pool_rows.items()
    }
    assert len({r["worker"] for r in ray_rows.values()}) >= 2  # both nodes' actors ran jobs
