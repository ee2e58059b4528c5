"""sgi_drake's numerical modules run numpy's and scipy's BLAS on one thread (sgi_drake.blas),
unless SGI_DRAKE_BLAS_THREADS says otherwise."""

from __future__ import annotations

import json
import os
import subprocess
import sys

PROBE = """
import json, warnings
warnings.simplefilter("always")
with warnings.catch_warnings(record=True) as caught:
    import sgi_drake.evaluation  # the numerical core, as every command loads it
from threadpoolctl import threadpool_info
print(json.dumps({"threads": sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}),
                  "warnings": [str(w.message) for w in caught]}))
"""

BASELINE = """
import json, numpy, scipy.linalg
from threadpoolctl import threadpool_info
print(json.dumps(sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})))
"""


def _run(code: str, value: str | None):
    env = {k: v for k, v in os.environ.items() if k not in ("SGI_DRAKE_BLAS_THREADS", "OPENBLAS_NUM_THREADS",
                                                             "OMP_NUM_THREADS")}
    env["OPENBLAS_NUM_THREADS"] = "2"  # the libraries' own default here, whatever the machine
    if value is not None:
        env["SGI_DRAKE_BLAS_THREADS"] = value
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.splitlines()[-1])


def test_one_blas_thread_by_default_and_the_environment_decides_otherwise():
    assert _run(BASELINE, None) == [2]
    assert _run(PROBE, None) == {"threads": [1], "warnings": []}
    assert _run(PROBE, "2")["threads"] == [2]
    assert _run(PROBE, "keep")["threads"] == [2]
    bad = _run(PROBE, "many")
    assert bad["threads"] == [1]
    assert any("SGI_DRAKE_BLAS_THREADS='many'" in w for w in bad["warnings"]), bad
