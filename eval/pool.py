"""The process pool every study and benchmark uses: both cores, one BLAS thread per process.

mmv's problems are small (a few hundred unknowns), so BLAS threads only contend: with two
processes each running OpenBLAS's own threads on two cores, one SVD of refine's Jacobian took
0.5 s instead of 5 ms. Workers are spawned, not forked, so the setting reaches their BLAS
before it starts (a forked child inherits the parent's already running thread pool).
"""

from __future__ import annotations

import multiprocessing as mp
import os
from concurrent.futures import ProcessPoolExecutor

_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A spawn-context pool of ``workers`` processes, each with single-threaded BLAS."""
    for name in _THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))
