"""Entry of an isolated row's own process: ``python -m descriptorlqr.sweep PARAMS FOLDER KEEP_K PARENT``."""

import sys

from .rows import _row_process

if __name__ == "__main__":
    _row_process(sys.argv[1:])
