"""``python -m quadpend`` is the ``quadpend`` command."""

import sys

from quadpend.apps.cli import main

if __name__ == "__main__":
    sys.exit(main())
