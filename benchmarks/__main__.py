"""``python -m benchmarks``: run the registered benchmarks (see :mod:`benchmarks.run`)."""

import sys

from .run import main

sys.exit(main())
