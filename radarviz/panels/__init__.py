"""GUI panels, one module each. A panel builds its controls in ``__init__(app)``; its callbacks only
record changes through the app; ``update(result)`` (optional) refreshes what it shows on each draw."""


def set_content(handle, text: str) -> None:
    """Markdown content, sent only when it changed (every GUI update re-renders the panel in the browser)."""
    if handle.content != text:
        handle.content = text
