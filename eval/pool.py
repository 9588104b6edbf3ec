"""The process pool every study and benchmark uses: both cores, one BLAS thread per process.

mmv's problems are small (a few hundred unknowns), so BLAS threads only contend: with two
processes each running OpenBLAS's own threads on two cores, one SVD of refine's Jacobian took
0.5 s instead of 5 ms. Workers are spawned, not forked, so the setting reaches their BLAS
before it starts (a forked child inherits the parent's already running thread pool).

A study that outgrows one machine runs on a Dask cluster instead (``--scheduler ADDRESS``,
:func:`process_pool`): the optional extra ``mmv[dask]`` (``dask.distributed``), never needed
otherwise. Its workers are the cluster's; start them with ``OPENBLAS_NUM_THREADS=1`` (and one
thread each) for the same reason.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
from concurrent.futures import Executor, ProcessPoolExecutor

from mmv.errors import InputError

_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def process_pool(workers: int, scheduler: str | None = None) -> Executor:
    """A spawn-context pool of ``workers`` processes, each with single-threaded BLAS; with
    ``scheduler``, an executor on that Dask cluster instead (``workers`` is then the
    cluster's business).

    Either is a context manager whose ``map(fn, items)`` gives the results in the items'
    order; ``fn`` must be a module-level function, importable where it runs.
    """
    if scheduler is not None:
        return DaskPool(scheduler)
    for name in _THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))


class DaskPool(Executor):
    """``map`` on a ``dask.distributed`` cluster, as a :class:`concurrent.futures.Executor`.

    Connects on entering (``distributed.Client(address)``) and disconnects on leaving; the
    cluster itself is left running.
    """

    def __init__(self, address: str):
        try:
            from distributed import Client
        except ImportError:
            raise InputError(f"--scheduler {address}: needs dask.distributed, the optional "
                             "extra: pip install 'mmv[dask]'") from None
        self.address = address
        self._client_type = Client
        self._client = None

    def __enter__(self) -> DaskPool:
        try:
            self._client = self._client_type(self.address)
        except OSError as e:
            raise InputError(f"--scheduler {self.address}: no Dask scheduler there ({e})") \
                from None
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()

    def submit(self, fn, /, *args, **kwargs):
        """Run ``fn(*args, **kwargs)`` on the cluster: a future."""
        return self._executor().submit(fn, *args, **kwargs)

    def map(self, fn, *iterables, timeout=None, chunksize=1):
        """``fn`` over ``iterables`` on the cluster, results in order (as ``Executor.map``)."""
        return self._executor().map(fn, *iterables, timeout=timeout)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Close the connection to the cluster (the cluster itself runs on)."""
        if self._client is not None:
            self._client.close()
            self._client = None

    def _executor(self):
        if self._client is None:
            raise RuntimeError("DaskPool: use it in a with block")
        return self._client.get_executor(pure=False)


def add_scheduler_option(parser: argparse.ArgumentParser) -> None:
    """The benchmarks' ``--scheduler ADDRESS`` option (see :func:`process_pool`)."""
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run on this Dask scheduler (tcp://host:8786) instead of local "
                             "processes; needs the extra mmv[dask]")


def map_tasks(fn, tasks: list, workers: int) -> list:
    """``fn`` over ``tasks``, in their order: on a pool of ``workers`` processes
    (:func:`process_pool`) when more than one, else here."""
    if workers > 1:
        with process_pool(workers) as pool:
            return list(pool.map(fn, tasks))
    return [fn(t) for t in tasks]
