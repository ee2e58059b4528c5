"""One BLAS thread for sgi_drake's small dense algebra.

Every matrix sgi_drake factors is small: KKT systems of a few dozen rows, 3×3 IK steps,
fitted patches. OpenBLAS's threads never pay off at that size, and when the other cores are
busy (a batch's workers, a simulation, a second process) waking them costs more than the
work. On this project's 2-core machine, with the other core busy, one LU solve of a 27×27
KKT system with 10 right-hand sides took 21 µs on one thread and 37–1 505 µs with OpenBLAS's
default two; a corrected SGI iteration on the cylinder 14–20 ms against 25–29 ms (the same
iterates to the last bit either way).

So the numerical modules import this one, which limits the BLAS libraries loaded in the
process (numpy's and scipy's OpenBLAS) to one thread with threadpoolctl. The limit is the
process's: set ``SGI_DRAKE_BLAS_THREADS`` to a number to choose another, or to ``keep`` to
leave the libraries as they are (anything else is warned about, and one thread is used).
"""

from __future__ import annotations

import os
import warnings

import numpy  # noqa: F401  (loads numpy's BLAS, so that the limit reaches it)
import scipy.linalg  # noqa: F401  (and scipy's)
from threadpoolctl import threadpool_limits

ENV = "SGI_DRAKE_BLAS_THREADS"


def _limit() -> int | None:
    """The thread count asked for (None: leave the libraries alone)."""
    value = os.environ.get(ENV, "1").strip()
    if value == "keep":
        return None
    try:
        threads = int(value)
    except ValueError:
        threads = 0
    if threads < 1:
        warnings.warn(f"{ENV}={value!r} is not a positive integer or 'keep': using 1 BLAS thread",
                      stacklevel=2)
        return 1
    return threads


THREADS = _limit()
if THREADS is not None:
    threadpool_limits(limits=THREADS, user_api="blas")
