"""``python -m quadrs``: the command line."""

import sys

from .cli import main

sys.exit(main())
