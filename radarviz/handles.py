"""Small helpers over viser GUI handles, below the panels and the layers (both use them)."""

from __future__ import annotations

from typing import Any

__all__ = ["set_content"]


def set_content(handle: Any, text: str) -> None:
    """Markdown content, sent only when it changed (every GUI update re-renders the panel in the browser)."""
    if handle.content != text:
        handle.content = text
