"""The ``--frames A:B`` option of the export commands (export-demo, export-foxglove): one parser below
them, so that no command imports another (import-linter's independence contract over radarviz.commands)."""

from __future__ import annotations

from core.errors import DataError

__all__ = ["parse_frames"]


def parse_frames(text: str | None, n: int) -> range:
    """"A:B" -> range(A, B) inside [0, n); None -> every frame. DataError for a bad or empty range."""
    if text is None:
        return range(n)
    a, sep, b = str(text).partition(":")
    try:
        lo = int(a) if a.strip() else 0
        hi = int(b) if b.strip() else n
    except ValueError:
        raise DataError(f"--frames {text!r}: expected A:B with integers") from None
    if not sep or lo < 0 or hi > n or lo >= hi:
        raise DataError(f"--frames {text!r}: need 0 <= A < B <= {n} (the session has {n} frames)")
    return range(lo, hi)
