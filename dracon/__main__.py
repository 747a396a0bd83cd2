"""``python -m dracon``: the ``dracon`` command line (:func:`dracon.cli.main`)."""

import sys

from dracon.cli import main

if __name__ == "__main__":
    sys.exit(main())
