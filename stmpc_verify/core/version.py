"""The package version (one place; :mod:`stmpc_verify` re-exports it)."""

__version__ = "0.1.0"
