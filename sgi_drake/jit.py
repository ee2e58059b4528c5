"""The compiled kernels' decorator: numba, portable machine code, and the shipped cache.

numba compiles a kernel the first time it is called and caches the machine code on disk
(``cache=True``). Compiling all of sgi_drake's kernels takes about a minute, which every new
install, venv and worker machine would pay on its first run. So the package ships that cache
(``sgi_drake/kernels/<numba>-<python>-<machine>/``, made by ``tools/build_kernel_cache.py``)
and ``kernel`` copies a kernel's shipped entry into numba's own cache folder when that folder
has none for the kernel's current source; from there numba loads it as any cached kernel.

A cache entry is only valid for the CPU it was compiled for, so the kernels are compiled for
LLVM's ``generic`` CPU of the machine's architecture (x86-64: SSE2, no AVX), which every CPU
of that architecture runs: this module sets ``NUMBA_CPU_NAME=generic`` unless it is already
set, before numba is imported (``sgi_drake``'s modules import numba only through it). In a
process that imported numba before sgi_drake, numba has chosen the host CPU already: then the
kernels compile for it as usual (the shipped cache is not used). The generic code was as
fast as the host's (skylake-avx512) here: ``benchmarks/run.py --only gfo``, two runs each, gave
a cold GFO solve of 0.049–0.051 cvxpy re-solves against 0.055–0.082, a warm one 0.023–0.029
against 0.029–0.033.

Numba checks every entry against the kernel's source (its sha256 and bytecode), the numba
version and the CPU, and compiles whatever does not match: a stale or foreign shipped cache
costs time, never a wrong result.
"""

from __future__ import annotations

import os
import pickle
import platform
import shutil
import sys
from pathlib import Path

if "numba" not in sys.modules:  # numba reads its CPU once, when imported
    os.environ.setdefault("NUMBA_CPU_NAME", "generic")

import numba  # noqa: E402  (after the CPU is chosen: numba reads it on import)

SHIPPED = Path(__file__).resolve().parent / "kernels"


def shipped_dir() -> Path:
    """The shipped cache for this numba, Python and machine (it may not exist)."""
    tag = f"numba-{numba.__version__}-py{sys.version_info[0]}{sys.version_info[1]}-{platform.machine()}"
    return SHIPPED / tag


def kernel(fn):
    """``numba.njit`` with the on-disk cache (seeded from the shipped one) and NumPy's error
    model (x/0 is inf or nan, as in the NumPy reference, not ZeroDivisionError)."""
    dispatcher = numba.njit(cache=True, error_model="numpy")(fn)
    try:
        _seed(dispatcher._cache._cache_file)
    except (AttributeError, OSError, pickle.UnpicklingError, EOFError, ValueError):
        pass  # another numba's cache layout, or an unreadable folder: numba compiles as usual
    return dispatcher


def _index(path: Path) -> tuple[str, object] | None:
    """(numba version, source stamp) of a cache index, or None when there is none."""
    try:
        with open(path, "rb") as f:
            version = pickle.load(f)
            if version != numba.__version__:
                return version, None
            stamp, _ = pickle.loads(f.read())
    except FileNotFoundError:
        return None
    return version, stamp


def _seed(cache_file) -> None:
    """Copy the shipped entry of one kernel into numba's cache folder, unless that folder
    holds a current index of its own (which may have more entries: other CPUs, signatures)."""
    source = shipped_dir() / cache_file._index_name
    current = (numba.__version__, cache_file._source_stamp)
    if _index(source) != current:
        return  # nothing shipped for this kernel, or shipped for another source or numba
    target = Path(cache_file._index_path)
    if _index(target) == current:
        return
    base = cache_file._index_name[: -len(".nbi")]
    # The data files first, the index last, each under a temporary name and renamed: a
    # process reading the folder meanwhile sees the old index or the complete new one.
    for data in sorted(source.parent.glob(f"{base}.*.nbc")) + [source]:
        tmp = target.parent / f".{data.name}.{os.getpid()}.tmp"
        shutil.copyfile(data, tmp)
        os.replace(tmp, target.parent / data.name)
