"""GUI panels, one module each. A panel builds its controls in ``__init__(app)``; its callbacks only
record changes through the app; ``update(result)`` (optional) refreshes what it shows on each draw."""


def set_content(handle, text: str) -> None:
    """Markdown content, sent only when it changed (every GUI update re-renders the panel in the browser)."""
    if handle.content != text:
        handle.content = text


def keep_in_reports(session, name: str, data: str | bytes):
    """Write ``data`` to ``<session>/reports/<name>`` (atomically) and return that path; None without a session."""
    from core.fsio import atomic_write

    if session is None:
        return None
    out = session.reports_dir / name
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(out, data)
    return out
