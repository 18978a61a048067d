"""``python -m core.X`` entry points: parse, run, and turn a DataError into one line and exit code 2.

``radarviz`` (radarviz/cli.py) does the same for its subcommands; this is the core-side twin, since
core must not import the app.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable

from core.errors import DataError


def run_cli(prog: str, add_arguments: Callable[[argparse.ArgumentParser], None],
            run: Callable[[argparse.Namespace], int], description: str | None = None,
            argv: list[str] | None = None) -> int:
    """Build the parser with ``add_arguments``, call ``run(args)``; bad input -> stderr line, 2."""
    p = argparse.ArgumentParser(prog=f"python -m core.{prog}",
                                description=description.strip().splitlines()[0] if description else None)
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return int(run(args) or 0)
    except DataError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # a file system refusal no reader turned into a DataError: still one line
        print(f"{prog}: error: {os_error_line(e)}", file=sys.stderr)
        return 2


def os_error_line(e: OSError) -> str:
    """'PATH: Read-only file system' for an OSError (the path it names, then the system's reason)."""
    where = e.filename if e.filename is not None else ""
    reason = e.strerror or str(e)
    return f"{where}: {reason}" if where else reason
