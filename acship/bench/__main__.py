"""A benchmark worker: ``python -m acship.bench SPEC_JSON`` runs one configuration, prints its row."""

import sys

from .harness import _worker_main

sys.exit(_worker_main(sys.argv[1:]))
