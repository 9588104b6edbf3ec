"""The ``mmv`` command line: one module per command family (:mod:`mmv.cli.simulate`,
:mod:`mmv.cli.calibrate`, :mod:`mmv.cli.measure`, :mod:`mmv.cli.hardware`,
:mod:`mmv.cli.interop`, :mod:`mmv.cli.report`), what they share in :mod:`mmv.cli.common` and
:mod:`mmv.cli.output`, the group in :mod:`mmv.cli.main`. Each command parses, calls the
library, writes, and stays short."""

import os

# mmv's linear algebra is small (a few hundred unknowns at most): BLAS threads only contend
# for the cores, and on a busy 2-core machine they made one SVD of refine's Jacobian take
# 0.5 s instead of 5 ms (calibrate 8.7 s instead of 2.0 s). Set before numpy is imported;
# a user's own setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from mmv.cli.main import main  # noqa: E402  (after the BLAS settings)

__all__ = ["main"]
