"""eval/pool: the local process pool, or a Dask cluster with --scheduler (optional extra)."""

import sys

import pytest

from mmv.errors import InputError
from mmv.eval import bench_calibrate
from mmv.eval.pool import DaskPool, process_pool


def test_without_dask_the_scheduler_option_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(InputError, match=r"--scheduler tcp://here:8786: .*mmv\[dask\]"):
        process_pool(2, "tcp://here:8786")


def test_a_benchmark_session_on_a_dask_cluster_gives_the_local_figures():
    distributed = pytest.importorskip("distributed")
    seed = 1000
    local = bench_calibrate.one_session(seed)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        with process_pool(2, cluster.scheduler_address) as pool:
            assert isinstance(pool, DaskPool)
            (remote,) = list(pool.map(bench_calibrate.one_session, [seed]))
    assert remote["methods"] == local["methods"]
    for name, d in local["detectors"].items():
        assert remote["detectors"][name]["corner_errors_px"] == d["corner_errors_px"]
