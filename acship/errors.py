"""The one error type a user sees for bad input (leaf layer: imports nothing of acship).

Every message names the config key, flag or file and what is allowed, in the
user's words; the CLI prints it as one line and exits with status 2.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A config value, key, flag or input file is not allowed; the message names it."""


class OutputExists(ConfigError):
    """An output folder already holds a run (and neither --force nor --resume was given)."""
