"""``radarviz serve [--session DIR] [--host 127.0.0.1] [--port 8080]``: open the app on a session.

The session.toml is validated before anything starts (DataError -> one line, exit 2). A session
whose recording folder is missing still starts and says so in the browser.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

DEMO = Path(__file__).resolve().parents[2] / "sessions" / "demo"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--session", default=str(DEMO), help="session folder (default: the embedded demo)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; a busy port moves to the next free one)")
    p.add_argument("--sessions-root", metavar="DIR", default=None,
                   help="the Session tab opens and writes sessions only under this folder "
                        "(default: the parent of --session)")


def run(args: argparse.Namespace) -> int:
    from radarviz.app import App
    from radarviz.session import Session

    session = Session.load(args.session)  # raises DataError before the server exists
    print(f"radarviz: opening session {session.name!r} ({session.dir}) ...", flush=True)
    app = App(session, host=args.host, port=args.port)
    if app.pipeline is not None:  # labelling, jobs, sessions (radarviz.panels.sessions, docs/labelling.md)
        from radarviz.panels.sessions import install

        install(app, sessions_root=args.sessions_root)
    app.start()
    if app.problem:
        print(f"radarviz: warning: {app.problem} (the app shows this message)", flush=True)
    print(f"radarviz: serving {app.url}", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
    return 0
