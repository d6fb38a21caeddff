#!/usr/bin/env python3
"""Thin wrapper: `python scripts/simulate.py ARGS` is `acship simulate ARGS` (see `acship simulate --help`)."""

import sys

from acship.cli import main

if __name__ == "__main__":
    sys.exit(main(["simulate", *sys.argv[1:]]))
