"""Serve one session (labels, jobs and session tabs included), for browser tests that need a separate process
(kill -9, restart). usage: serve_session.py SESSION_DIR URL_FILE

Writes the page's URL (with this start's token) to URL_FILE once the first frame is drawn, then
serves until killed. The token comes from RADARVIZ_TOKEN when set, so a restarted server keeps the
one the open pages hold in their cookie (as ``radarviz serve`` does on a re-exec).
"""

import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from radarviz.app import App  # noqa: E402
from radarviz.session import Session  # noqa: E402


def main() -> None:
    session = Session.load(sys.argv[1])
    app = App(session, port=0, token=os.environ.get("RADARVIZ_TOKEN") or True, restart=lambda folder: None)
    app.start()
    app.wait_drawn(lambda r: True, timeout=300)
    tmp = Path(sys.argv[2] + ".tmp")
    tmp.write_text(app.url)
    tmp.replace(sys.argv[2])
    while True:
        time.sleep(3600)


if __name__ == "__main__":
    main()
