#!/usr/bin/env python3
"""Thin wrapper: `python scripts/ablation.py ARGS` is `acship sweep ARGS` (see `acship sweep --help`)."""

import sys

from acship.cli import main

if __name__ == "__main__":
    sys.exit(main(["sweep", *sys.argv[1:]]))
