"""The package version (a leaf module: the files' provenance and the CLI read it from here)."""

__version__ = "0.1.0"
