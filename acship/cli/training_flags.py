"""The flags the training commands share (``acship apg train``, ``acship rl train``, and the progress flag of
every command): one definition each, so that their meaning and help read the same everywhere."""

from __future__ import annotations

import argparse


def quiet(p: argparse.ArgumentParser) -> None:
    """``-q`` / ``--quiet`` / ``--no-progress``: no progress bars (``args.no_progress``)."""
    p.add_argument("-q", "--quiet", "--no-progress", dest="no_progress", action="store_true",
                   help="no progress bars on stderr (default: shown, and only when stderr is a terminal)")


def training_flags(t: argparse.ArgumentParser, seed_help: str, set_example: str, force_help: str) -> None:
    """``--seed``, ``--set`` (repeatable), ``--force`` and ``-q`` of a training command; ``seed_help`` says what
    the seed seeds, ``set_example`` gives example overrides, ``force_help`` what --force replaces."""
    t.add_argument("--seed", type=int, default=None, help=f"seed of {seed_help}")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help=f"override a config key, e.g. {set_example} (repeatable; default: none)")
    t.add_argument("--force", action="store_true", help=f"{force_help} (default: refuse)")
    quiet(t)
