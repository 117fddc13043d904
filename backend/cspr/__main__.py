"""``python -m cspr``: the same as the ``cspr`` console script."""

import sys

from cspr.cli import main

sys.exit(main())
