"""``python -m quadpend`` is the ``quadpend`` command."""

import sys

from quadpend.apps.cli import main

sys.exit(main())
