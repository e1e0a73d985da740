"""``python -m sbw``: the same as the ``sbw`` console script."""

import sys

from sbw.cli import main

sys.exit(main())
