"""Speed and scale measurements of gantryctl, reported as ratios against a baseline.

Run ``python -m benchmarks`` (see ``benchmarks/README.md``). Every module in this
package other than ``run`` and ``__main__`` is imported by the harness and may add
entries with :func:`benchmarks.run.register`; nothing else needs editing to add one.

This file stays free of imports on purpose: the harness pins the BLAS thread count
before numpy is first imported.
"""
