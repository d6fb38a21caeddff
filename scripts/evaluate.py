#!/usr/bin/env python3
"""Thin wrapper: `python scripts/evaluate.py ARGS` is `acship evaluate ARGS` (see `acship evaluate --help`)."""

import sys

from acship.cli import main

if __name__ == "__main__":
    sys.exit(main(["evaluate", *sys.argv[1:]]))
