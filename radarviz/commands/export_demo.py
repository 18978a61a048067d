"""``radarviz export-demo SESSION --frames A:B --output DIR``: a demo that plays from a static web server.

    radarviz export-demo SESSION [--frames A:B] --output DIR [--layers radar,labels,...] [--every K]
                         [--seconds-per-frame S] [--overwrite]

The app is built on the session without serving a page (``radarviz.app.App`` on an ephemeral
loopback port behind a fresh token that is never printed, so nobody can use it; no draw thread): its own layers draw each frame A, A+K, ... < B, and viser's scene
serializer (``ViserServer.get_scene_serializer``) records the scene messages, with the time from each
recorded frame to the next (the sequence's own frame times) inserted as sleeps; ``--seconds-per-frame``
plays each frame for a fixed time instead (a slow renderer, e.g. software WebGL, needs more than the
0.1 s of a frame to draw one). GUI messages are not part of a scene recording, so the legend is drawn
into the scene itself: a picture of the app's own legend entries for the recorded layers (the doppler
colour bar, the label states, the predicted classes, the RDM lines), lying by the ego, the right way
up from the top-down start view (:func:`legend_pose`, ``LEGEND_WXYZ``).

DIR holds ``recording.viser`` (zstd-compressed msgpack, viser's format), ``viewer.html`` (viser's own
client build, copied from the installed package), ``index.html`` (opens the viewer in its playback
mode on the recording, from the app's top-down camera: a timeline with play / pause that loops) and ``demo.json`` (what was
recorded). ``python -m http.server`` in DIR and open http://127.0.0.1:8000/ to watch it.

Each frame is drawn by the layers alone (no GUI panel updates: they are not recorded), and the
recording is thinned before it is written (``radarviz.commands.export_demo_record``: plotly.js and
the Labels tab's pick boxes left out, radar positions as float16). ``--layers`` leaves out what is
not needed (the default records radar points, label boxes, predicted boxes, the radial distance map
and the ego; rasters such as the free-space target add a PNG per frame), and ``--every K`` keeps
every K-th frame (played at the same speed, so motion jumps K frames at a time). The 200-frame demo
is about 20 MB (docs/export-demo.md).

The folder is written with ``core.fsio.atomic_dir`` (built beside DIR, renamed at the end, with
radarviz's owned-folder marker); ``--overwrite`` replaces only a folder radarviz wrote.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

from core.errors import DataError
from radarviz.commands.export_demo_record import thin_recording
from radarviz.frame_range import parse_frames

__all__ = ["add_arguments", "run", "parse_frames", "export_demo", "legend_pose", "DEFAULT_LAYERS", "LEGEND_WXYZ"]

DEFAULT_LAYERS = ("radar", "labels", "pred_boxes", "rdm", "ego")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", help="session folder (with session.toml)")
    p.add_argument("--frames", default=None, metavar="A:B", help="frames A..B-1 (default: all)")
    p.add_argument("--output", required=True, metavar="DIR", help="folder to create")
    p.add_argument("--layers", default=",".join(DEFAULT_LAYERS), metavar="NAME[,NAME...]",
                   help="layers to record (the app's layer names; default: %(default)s)")
    p.add_argument("--every", type=int, default=1, metavar="K", help="record every K-th frame")
    p.add_argument("--seconds-per-frame", type=float, default=None, metavar="S",
                   help="playback time of each recorded frame (default: the sequence's own frame times)")
    p.add_argument("--overwrite", action="store_true", help="replace a folder export-demo wrote")


# the legend's picture lies in the ground plane, so it turns with the scene; viser draws an image turned
# by pi about its x axis (image top towards local -y, seen from below): this pose turns it back and
# then -90 degrees about z, so that from the top-down camera (+x forward is up on the screen, +y left)
# the picture reads the right way up: its top towards +x, its right towards -y
LEGEND_WXYZ = (0.0, 0.5 ** 0.5, -(0.5 ** 0.5), 0.0)
LEGEND_GAP_M = 4.0  # between the ego and the legend's nearer corner
# above every point and box (boxes stand at most ~4 m tall), so that nothing is drawn over the legend;
# from the start view's ~65 m height it looks ~14 % larger and farther out than at the ground
LEGEND_Z_M = 8.0


def legend_pose(width_px: int, height_px: int, range_m: float) -> tuple[tuple[float, float, float], float, float]:
    """(centre (rig frame, m), render width, render height) of the legend picture: beside the ego,
    behind it and to its right as the top-down camera shows it (its top-left corner LEGEND_GAP_M from
    the ego on both axes), 0.36 x ``range_m`` wide (the start view shows +-range_m), so it is in the
    first view and readable, LEGEND_Z_M above the ground so that no point or box covers it."""
    width_m = 0.36 * float(range_m)
    height_m = width_m * height_px / width_px
    centre = (-LEGEND_GAP_M - height_m / 2, -LEGEND_GAP_M - width_m / 2, LEGEND_Z_M)
    return centre, width_m, height_m


def _add_legend(app) -> None:
    """The legend of the recorded layers (the entries the app's legend shows, doppler and RDM keys
    included) drawn into the scene by the ego: GUI messages are not part of a recording."""
    from radarviz.panels.legend import shown_entries
    from radarviz.panels.views import DEFAULT_RANGE_M
    from radarviz.view_figure import legend_picture

    entries = shown_entries(app.layers)
    if not entries:
        return
    pic = legend_picture(entries)
    centre, w, h = legend_pose(pic.shape[1], pic.shape[0], DEFAULT_RANGE_M)
    app.server.scene.add_image("/legend", pic, render_width=w, render_height=h, format="png",
                               position=centre, wxyz=LEGEND_WXYZ)


def _draw_scene(app, i: int, problems: list[str]) -> None:
    """Frame i's scene as the app draws it (its layers from one pipeline result, the ground flushed),
    without the GUI panels' updates: the panels are not part of a scene recording, and their plots
    (the Thresholds tab's evidence histograms) cost more a frame than the layers. A network failure
    is noted (the frame is recorded without predictions)."""
    r = app.pipeline.result(i, app.params)
    if r.net_error is not None:
        problems.append(f"inference: {r.net_error}")
    with app.server.atomic():
        for layer in app.layers:
            layer.draw(r)
        app.ground.flush()


def export_demo(session_dir: str | Path, out: str | Path, frames: str | None = None,
                layers: tuple[str, ...] = DEFAULT_LAYERS, every: int = 1, overwrite: bool = False,
                seconds_per_frame: float | None = None) -> dict:
    """Write the demo folder (see the module docstring); returns what demo.json says."""
    import viser

    from core.fsio import atomic_dir, check_replaceable
    from core.progress import progress_bar
    from radarviz.app import App
    from radarviz.session import Session
    from radarviz.webguard import new_token

    out = Path(out)
    check_replaceable(out, overwrite, kind="demo")
    if every < 1:
        raise DataError(f"--every must be at least 1, got {every}")
    if seconds_per_frame is not None and not (0.0 < seconds_per_frame <= 3600.0):
        raise DataError(f"--seconds-per-frame must be in (0, 3600], got {seconds_per_frame}")
    session = Session.load(session_dir)
    t0 = time.perf_counter()
    # viser has no server without a socket: loopback, port 0 and a fresh token that is never printed or
    # stored, so no other page or process can use the app (or its Delete button) while it records
    app = App(session, host="127.0.0.1", port=0, token=new_token(), keep_state="read")  # never writes or moves state.toml
    try:
        if app.pipeline is None:
            raise DataError(f"cannot be shown: {app.problem}", path=session_dir)
        names = [layer.name for layer in app.layers]
        unknown = [n for n in layers if n not in names]
        if unknown or not layers:
            raise DataError(f"--layers: {unknown or 'none given'} not among the app's layers {names}")
        idx = list(parse_frames(frames, len(app.pipeline)))[::every]
        for layer in app.layers:
            layer.gui_visible.value = layer.name in layers
        _add_legend(app)
        times = np.asarray(app.sequence.times, np.float64)
        serializer = app.server.get_scene_serializer()
        problems: list[str] = []
        with progress_bar(len(idx), "export-demo") as bar:  # a bar at a terminal (core.progress)
            for k, i in enumerate(idx):
                _draw_scene(app, i, problems)
                nxt = idx[k + 1] if k + 1 < len(idx) else None
                dt = float(times[nxt] - times[i]) if nxt is not None else float(np.median(np.diff(times)) if len(times) > 1 else 0.1)
                serializer.insert_sleep(max(dt, 0.0) if seconds_per_frame is None else float(seconds_per_frame))
                bar.update()
        thinned = thin_recording(serializer)
        data = serializer.serialize()
        setting = app.params.precision if app.params.inference and app.params.checkpoint else "none"
    finally:
        app.stop()
    client = Path(viser.__file__).parent / "client" / "build" / "index.html"
    if not client.is_file():
        raise DataError("viser's client build is missing from the installed package", path=client)
    record = {"format": "radarviz-demo/1", "session": str(session_dir), "frames": idx, "layers": list(layers),
              "viser": viser.__version__, "recording_bytes": len(data), "seconds": time.perf_counter() - t0,
              "inference": setting, "problems": sorted(set(problems)), "thinned": thinned}
    with atomic_dir(out, overwrite, kind="demo") as tmp:
        (tmp / "recording.viser").write_bytes(data)
        shutil.copyfile(client, tmp / "viewer.html")
        (tmp / "index.html").write_text(_index_html())
        (tmp / "demo.json").write_text(json.dumps(record, indent=1) + "\n")
    record["folder_bytes"] = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    return record


def _viewer_url() -> str:
    """viewer.html in playback mode on the recording, with the app's top-down camera as the start view
    (the camera is not part of a scene recording; viser's client reads it from these URL parameters)."""
    from radarviz.app import TOPDOWN_CAMERA

    pos, look, up = (",".join(f"{v:g}" for v in vec) for vec in TOPDOWN_CAMERA)
    return (f"viewer.html?playbackPath=recording.viser&initialCameraPosition={pos}"
            f"&initialCameraLookAt={look}&initialCameraUp={up}")


def _index_html() -> str:
    url = _viewer_url()
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>radarviz demo</title>
<meta http-equiv="refresh" content="0; url={url}">
</head><body><p><a href="{url}">Open the radarviz demo</a>
(needs a web server: <code>python -m http.server</code> in this folder).</p></body></html>
"""


def run(args: argparse.Namespace) -> int:
    layers = tuple(x.strip() for x in str(args.layers).split(",") if x.strip())
    r = export_demo(args.session, args.output, args.frames, layers, args.every, args.overwrite,
                    args.seconds_per_frame)
    print(f"recorded {len(r['frames'])} frames ({', '.join(r['layers'])}) in {r['seconds']:.1f} s: "
          f"{r['folder_bytes'] / 1e6:.1f} MB in {args.output} (recording {r['recording_bytes'] / 1e6:.1f} MB)")
    print(f"demo: {args.output}")
    return 0
