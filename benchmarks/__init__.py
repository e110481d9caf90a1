"""Speed and scale measurements of gantryctl, reported as ratios against a baseline.

Run ``python -m benchmarks`` (see ``benchmarks/README.md``). Every module in this
package other than ``run`` and ``__main__`` is imported by the harness and may add
entries with :func:`benchmarks.run.register` (or define ``run()``); nothing else needs
editing to add one.

Importing the package pins the BLAS and OpenMP pools to one thread before any module
of it imports numpy (so ``python -m benchmarks.<module>`` is single-threaded too); the
harness also wraps the entries in ``threadpoolctl.threadpool_limits(1)``.
"""

import os as _os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ[_var] = "1"
