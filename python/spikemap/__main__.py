"""``python -m spikemap``: the command line of :mod:`spikemap.cli`."""

import sys

from spikemap.cli import main

sys.exit(main())
