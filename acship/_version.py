"""The package version (leaf: imported by outputs that record it)."""

__version__ = "0.1.0"
