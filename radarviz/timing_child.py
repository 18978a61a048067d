"""Time a checkpoint's inference settings in a child process that the app can stop.

The first selection of a checkpoint whose settings are not in the speed cache times them in the
background (radarviz.inference.default_setting with ``measure=True``: real inference sessions, seconds
to a minute). In a thread of the app that work could not be interrupted: ``App.stop()`` would wait for
it or leave it running with the app's native pools. Here it runs as ``python -m radarviz.timing_child
CHECKPOINT`` in its own process group; :func:`time_settings` waits for it, and kills the group when its
``cancel`` event is set (the app stopping), so the owner ends it in bounded time. The child writes the
speed cache as before (core.inference.machine) and prints one JSON line ``{"setting", "why"}``.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

__all__ = ["time_settings", "main"]

log = logging.getLogger(__name__)

POLL_S = 0.1


def time_settings(checkpoint: str | Path, cancel: threading.Event, *,
                  argv: list[str] | None = None) -> tuple[str, str] | None:
    """(setting label, why) once the child has timed ``checkpoint``'s settings; None when ``cancel``
    was set first (the child is killed) or the child failed (its last line is logged).
    ``argv`` replaces the child's command (tests)."""
    cmd = argv or [sys.executable, "-m", "radarviz.timing_child", str(checkpoint)]
    env = dict(os.environ)
    env.pop("RADARVIZ_TOKEN", None)  # the server's secret stays with the server
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                            env=env, start_new_session=True)
    try:
        while proc.poll() is None:
            if cancel.wait(POLL_S):
                return None
        out, err = proc.communicate()
    finally:
        if proc.poll() is None:  # cancelled (or interrupted): the whole group, then reap it
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            proc.communicate()
    lines = out.decode("utf-8", "replace").strip().splitlines()
    try:
        got = json.loads(lines[-1]) if proc.returncode == 0 and lines else None
        return str(got["setting"]), str(got["why"])
    except (ValueError, KeyError, TypeError):
        tail = (err.decode("utf-8", "replace").strip().splitlines() or ["no output"])[-1]
        log.warning("timing the settings of %s failed (exit code %s): %s", checkpoint, proc.returncode, tail)
        return None


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m radarviz.timing_child CHECKPOINT", file=sys.stderr)
        return 2
    from radarviz.inference import default_setting

    setting, why = default_setting(args[0], measure=True)
    print(json.dumps({"setting": setting, "why": why}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
