"""Imported only when a registry resolves it (tests/test_architecture.py checks laziness)."""

VALUE = 42
