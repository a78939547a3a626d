"""Shared test fixtures."""

import logging

import pytest


@pytest.fixture(autouse=True)
def restore_logging():
    """The CLI configures the root logger; give every test the handlers it started with."""
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)
