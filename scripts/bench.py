#!/usr/bin/env python3
"""Thin wrapper: `python scripts/bench.py ARGS` is `acship bench ARGS` (see `acship bench --help`)."""

import sys

from acship.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
