"""``python -m swimbench``: the ``swimbench`` command line (:func:`swimbench.cli.main`)."""

import sys

from swimbench.cli import main

sys.exit(main())
