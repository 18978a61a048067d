"""``radarviz serve [--session DIR] [--host 127.0.0.1] [--port 8080] [--no-token] [--cache-mb 1500]``.

The session.toml, the host and the port are validated before anything starts (DataError -> one
line, exit 2: a port outside 0-65535, a busy port, a host that is not an address of this machine).
A session whose recording folder is missing still starts and says so in the browser.

Only the app's own page can use the server, with the secret token of this start in its URL (printed
as ``serving http://HOST:PORT/?token=...``; see radarviz.webguard). The token is taken from the
environment variable RADARVIZ_TOKEN when set, else made new, and is put there so that the server
re-executing itself on another session (the Session tab) keeps it and open tabs reconnect.
``--no-token`` is allowed only on a loopback host (the Origin check still applies). A host that
other machines can reach prints one warning line saying so.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

from core.errors import DataError
from radarviz.pipeline import DEFAULT_CACHE_MB
from radarviz.webguard import check_bind, check_token, is_loopback

DEMO = Path(__file__).resolve().parents[2] / "sessions" / "demo"
TOKEN_ENV = "RADARVIZ_TOKEN"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--session", default=str(DEMO), help="session folder (default: the embedded demo)")
    p.add_argument("--host", default="127.0.0.1",
                   help="interface to bind (default 127.0.0.1: this machine only; 0.0.0.0: every interface)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; 0: any free port)")
    p.add_argument("--no-token", action="store_true",
                   help="serve without the secret token in the URL (only with a loopback --host)")
    p.add_argument("--cache-mb", type=float, default=DEFAULT_CACHE_MB,
                   help=f"memory for every per-frame cache together, in MiB (default {DEFAULT_CACHE_MB:g})")
    p.add_argument("--sessions-root", metavar="DIR", default=None,
                   help="the Session tab opens and writes sessions only under this folder "
                        "(default: the parent of --session)")


def run(args: argparse.Namespace) -> int:
    from core.memory import check_memory
    from radarviz.app import App
    from radarviz.session import Session

    if not (math.isfinite(args.cache_mb) and args.cache_mb > 0):
        raise DataError(f"--cache-mb {args.cache_mb}: must be finite and > 0")
    token: str | bool = True
    if args.no_token:
        token = False
    elif os.environ.get(TOKEN_ENV):
        token = check_token(os.environ[TOKEN_ENV], f"environment variable {TOKEN_ENV}")
    if args.no_token and not is_loopback(args.host):
        raise DataError(f"--no-token: only with a loopback --host (127.0.0.1, localhost, ::1); {args.host!r} "
                        "is reachable from other machines")
    check_bind(args.host, args.port)
    session = Session.load(args.session)  # raises DataError before the server exists
    check_memory(session.config, "app", session.toml_path)  # core.memory: a grid that cannot fit, before any work
    print(f"radarviz: opening session {session.name!r} ({session.dir}) ...", flush=True)
    app = App(session, host=args.host, port=args.port, token=token, cache_mb=args.cache_mb,
              sessions_root=args.sessions_root)
    if app.token is not None:
        os.environ[TOKEN_ENV] = app.token  # kept by a re-exec on another session (radarviz.panels.sessions)
    app.start()
    if app.problem:
        print(f"radarviz: warning: {app.problem} (the app shows this message)", flush=True)
    if app.exposure_warning:
        print(app.exposure_warning, flush=True)
    print(f"radarviz: serving {app.url}", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
    return 0
