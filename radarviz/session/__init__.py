"""Session folders and what the app keeps in them.

``folder``: session.toml read and validated (:class:`Session`); ``create``: new / new-like / save-as
under a sessions root; ``state``: state.toml on disk; ``sync``: the app's state saved and restored.
"""

from radarviz.session.folder import SESSION_NAME, SOURCE_KEYS, Session, read_session_toml

__all__ = ["Session", "SOURCE_KEYS", "SESSION_NAME", "read_session_toml"]
