"""The library's one user-facing error type.

Every function that reads user input (files, configs, checkpoints, bags) raises
:class:`DataError` with a message that names *what* (file, key, topic, token) and
*what is wrong*. Low-level ``OSError`` / parser errors are re-raised as DataError.
"""

from __future__ import annotations

from pathlib import Path


class DataError(ValueError):
    """Bad input that a person can fix. The message names the source and the problem."""

    def __init__(self, message: str, *, path: str | Path | None = None) -> None:
        self.path = None if path is None else Path(path)
        text = message if path is None else f"{path}: {message}"
        super().__init__(text)


def data_error(path: str | Path | None, message: str) -> DataError:
    """Build (not raise) a DataError; lets callers write ``raise data_error(p, "...") from e``."""
    return DataError(message, path=path)


class SkippedRecordWarning(UserWarning):
    """A record of the input (a table row, a message, a journal line) was left out, and why.

    Readers warn with it where the reference tool would skip the record too; commands collect these
    warnings and list them in what they report (eval's report, the app's notifications).
    """


class SkippedSweepWarning(SkippedRecordWarning):
    """A radar or LiDAR sweep could not be read and was left out."""


class OldFormatWarning(UserWarning):
    """A file was read whose format id is the older name of a current format; it is read as that format."""
