"""``python -m quadrs.cli``: the command line (as ``python -m quadrs``)."""

import sys

from . import main

sys.exit(main())
