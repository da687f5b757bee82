"""The package version, one place (pyproject.toml's `version` must match: tested)."""

__version__ = "0.2.0"
