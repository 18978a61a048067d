"""GUI panels, one module each. A panel builds its controls in ``__init__(app)``; its callbacks only
record changes through the app; ``update(result)`` (optional) refreshes what it shows on each draw.
A panel sees the app as a :class:`radarviz.context.AppContext` and hears from the others through its
events (radarviz.events)."""

from radarviz.handles import set_content

__all__ = ["set_content", "keep_in_reports"]


def keep_in_reports(session, name: str, data: str | bytes):
    """Write ``data`` to ``<session>/reports/<name>`` (atomically) and return that path; None without a session."""
    from core.fsio import atomic_write

    if session is None:
        return None
    out = session.reports_dir / name
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(out, data)
    return out
