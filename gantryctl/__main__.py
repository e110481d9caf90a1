"""``python -m gantryctl``: the command line (:func:`gantryctl.cli.main`)."""

import sys

from .cli import main

if __name__ == "__main__":  # importing the module (package walks, docs) runs nothing
    sys.exit(main())
