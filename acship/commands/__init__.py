"""Implementations of the CLI's subcommands (thin: build from config, call the library, write)."""
