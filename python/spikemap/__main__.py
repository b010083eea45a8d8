"""``python -m spikemap``: the command line of :mod:`spikemap.cli`."""

import sys

from spikemap.cli import main

if __name__ == "__main__":
    sys.exit(main())
