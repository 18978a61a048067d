"""The inference tests' small model and real frames."""

from tests.core.inference.conftest import frames, model  # noqa: F401
