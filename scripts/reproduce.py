#!/usr/bin/env python3
"""Thin wrapper: `python scripts/reproduce.py ARGS` is `acship reproduce ARGS` (see `acship reproduce --help`)."""

import sys

from acship.cli import main

if __name__ == "__main__":
    sys.exit(main(["reproduce", *sys.argv[1:]]))
