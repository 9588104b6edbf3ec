"""Settings for the whole test run, applied before any test module imports numpy.

mmv's linear algebra is small: BLAS threads only contend for the cores. ``mmv.cli`` limits
them for a user's process, but under pytest numpy is imported before it, so the limit must
be set here (an arm report's test took 1,365 s with threaded BLAS on a busy 2-core machine,
73 s without). A setting in the environment wins.
"""

import os
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# MMV_HIDE_OPEN3D=1 runs the suite as on a Python that Open3D has no wheels for (3.13 and
# newer): `import open3d` fails, tests of what needs it skip, and the rest must pass
# (tests/test_environment.py runs that). A test that needs Open3D in a process of its own
# skips as the others do (pytest.importorskip in this process).
if os.environ.get("MMV_HIDE_OPEN3D") == "1":
    sys.modules["open3d"] = None  # type: ignore[assignment]


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """The number of generated inputs tests/mmv/test_fuzz.py tried, when it ran."""
    count = getattr(config, "mmv_fuzz_inputs", 0)
    if count:
        terminalreporter.write_line(f"mmv fuzz: {count} inputs tried")
