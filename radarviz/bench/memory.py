"""``python -m radarviz.bench.memory [--cache-mb MB] [--plays N]``: the app server's memory while it
plays the demo.

Opens the demo session (200 frames, 800x800) with the bundled model and live inference (fp32), no
browser connected, and plays every frame from the first to the last ``--plays`` times, driven on
the server the way ``radarviz bench app`` plays (``app.set_playing``). Prints the resident set size
(VmRSS) of this process, which is the server, after start-up, after the first frame and after each
play, beside the bytes the frame caches hold by their own estimate and the byte budget
(``--cache-mb``, as ``radarviz serve --cache-mb``), and the peak (VmHWM). The matmul GFLOP/s of the
run is printed for scale beside the play times.

Run with another checkout's ``radarviz`` on the path (``PYTHONPATH=OTHER python
radarviz/bench/memory.py``) it measures that code the same way (an App without ``cache_mb`` is
built without it).
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
MB = 2**20


def rss_mb() -> tuple[float, float]:
    """(VmRSS, VmHWM) of this process in MiB (Linux /proc)."""
    fields = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        k, _, v = line.partition(":")
        if k in ("VmRSS", "VmHWM"):
            fields[k] = int(v.split()[0]) / 1024.0
    return fields["VmRSS"], fields["VmHWM"]


def play_once(app: Any, timeout_s: float, frames: int | None = None) -> float:
    """Play frames 0..n-1 once (the player runs free with no tab connected); returns the seconds."""
    n = min(len(app.pipeline), frames or len(app.pipeline))
    seen: set[int] = set()
    done = threading.Event()

    def on_frame(r: Any) -> None:
        if app.playing:
            seen.add(r.index)
            if len(seen) >= n:
                done.set()

    app.set_playing(False)
    app.set_frame(0)
    app.wait_drawn(lambda r: r.index == 0, timeout=300)
    unsubscribe = app.on_frame_change(on_frame)
    t0 = time.perf_counter()
    app.set_playing(True, 1000.0)
    ok = done.wait(timeout_s)
    app.set_playing(False)
    unsubscribe()
    if not ok:
        raise SystemExit(f"bench memory: played {len(seen)} of {n} frames in {timeout_s:.0f} s")
    return time.perf_counter() - t0


def main(args: argparse.Namespace) -> int:
    from core.bench.common import matmul_gflops
    from radarviz.app import App
    from radarviz.session import Session

    defaults = dict(cache_mb=1500.0, plays=2, timeout=1800.0, frames=None, diagnose=False)
    args = argparse.Namespace(**{**defaults, **vars(args)})  # also under `radarviz bench` (its options only)
    rows = [("python, torch and radarviz imported", *rss_mb(), float("nan"))]
    session = Session.load(ROOT / "sessions" / "demo")
    ckpt = session.checkpoint_path()
    if ckpt is None:
        raise SystemExit("bench memory: the bundled model models/demo.pt is missing")
    kw = {"cache_mb": args.cache_mb} if "cache_mb" in inspect.signature(App).parameters else {}
    app = App(session, port=0, keep_state=False, **kw)
    if app.problem:
        raise SystemExit(f"bench memory: {app.problem}")
    app.set_params(dataclasses.replace(app.params, checkpoint=str(ckpt), inference=True, precision="fp32"))
    app.start()
    r = app.wait_drawn(lambda r: r.net is not None or r.net_error is not None, timeout=600)
    if r.net is None:
        raise SystemExit(f"bench memory: no inference: {r.net_error}")

    def cache_mb() -> float:
        return getattr(app.pipeline, "cache_bytes", float("nan") * MB) / MB

    rows.append(("app started, first frame drawn", *rss_mb(), cache_mb()))
    gflops = matmul_gflops()
    times = []
    for k in range(args.plays):
        times.append(play_once(app, args.timeout, args.frames))
        n_played = min(len(app.pipeline), args.frames or len(app.pipeline))
        if args.diagnose:
            buf = app.server._websock_server._broadcast_buffer
            print(f"play {k + 1}: viser persistent messages {len(buf.message_from_id)}", flush=True)
        rows.append((f"after play {k + 1} of {n_played} frames ({times[-1]:.0f} s)", *rss_mb(), cache_mb()))
    limit = getattr(app.pipeline, "cache_limit", None)
    app.stop()

    budget = "none (entry counts)" if limit is None else f"{limit / MB:.0f} MiB"
    print(f"radarviz bench memory: demo session, {len(app.pipeline)} frames, bundled model, fp32 live inference, "
          f"no browser; frame-cache budget {budget}; matmul {gflops:.0f} GFLOP/s in the same run")
    print(f"{'when':<48} {'RSS MiB':>9} {'peak MiB':>9} {'caches MiB':>11}")
    for what, rss, peak, cached in rows:
        print(f"{what:<48} {rss:>9.0f} {peak:>9.0f} {cached:>11.0f}")
    base = rows[1][1]
    print(f"growth from the first frame to the end: {rows[-1][1] - base:+.0f} MiB "
          f"(budget {budget}); second play vs first: {rows[-1][1] - rows[-2][1]:+.0f} MiB; "
          f"plays {', '.join(f'{min(len(app.pipeline), args.frames or 10**9) / t:.1f}' for t in times)} frames/s")
    return 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    from radarviz.pipeline import DEFAULT_CACHE_MB

    p.add_argument("--cache-mb", type=float, default=DEFAULT_CACHE_MB, help="frame-cache budget (MiB)")
    p.add_argument("--plays", type=int, default=2, help="times to play the whole demo")
    p.add_argument("--timeout", type=float, default=1800.0, help="seconds one play may take")
    p.add_argument("--frames", type=int, default=None, help="play only the first N frames (default: all)")
    p.add_argument("--diagnose", action="store_true", help="also print viser's message buffer sizes")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    try:
        add_arguments(parser)
    except ImportError:  # another checkout's radarviz without DEFAULT_CACHE_MB
        parser.add_argument("--cache-mb", type=float, default=1500.0)
        parser.add_argument("--plays", type=int, default=2)
        parser.add_argument("--timeout", type=float, default=1800.0)
        parser.add_argument("--frames", type=int, default=None)
        parser.add_argument("--diagnose", action="store_true")
    raise SystemExit(main(parser.parse_args()))
