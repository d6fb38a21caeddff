#!/usr/bin/env python3
"""Thin wrapper: `python scripts/train.py ARGS` is `acship train ARGS` (see `acship train --help`)."""

import sys

from acship.cli import main

if __name__ == "__main__":
    sys.exit(main(["train", *sys.argv[1:]]))
