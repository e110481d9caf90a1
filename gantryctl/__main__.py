"""``python -m gantryctl``: the command line (:func:`gantryctl.cli.main`)."""

import sys

from .cli import main

sys.exit(main())
