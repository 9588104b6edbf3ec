"""Settings for the whole test run, applied before any test module imports numpy.

mmv's linear algebra is small: BLAS threads only contend for the cores. ``mmv.cli`` limits
them for a user's process, but under pytest numpy is imported before it, so the limit must
be set here (an arm report's test took 1,365 s with threaded BLAS on a busy 2-core machine,
73 s without). A setting in the environment wins.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """The number of generated inputs tests/mmv/test_fuzz.py tried, when it ran."""
    count = getattr(config, "mmv_fuzz_inputs", 0)
    if count:
        terminalreporter.write_line(f"mmv fuzz: {count} inputs tried")
