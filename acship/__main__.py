"""``python -m acship``: the command line (the same as the ``acship`` script)."""

import sys

from .cli import main

sys.exit(main())
