"""``radarviz import nuscenes|rosbag PATH``: create a session folder whose session.toml points at a recording.

Nothing large is copied: the session names the dataroot / bag by absolute path. The recording is opened
once (tables / bag index) so a broken one fails here, with a one-line reason, not later in the app.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import tomli_w

from core.errors import DataError
from core.fsio import atomic_write, check_output_place, make_folders, remove_created


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="kind", required=True, metavar="nuscenes|rosbag")
    n = sub.add_parser("nuscenes", help="a nuScenes folder (one scene per session)")
    n.add_argument("path", help="the dataroot (holds v1.0-mini/, samples/, sweeps/)")
    n.add_argument("--scene", help="scene name (default: the first in scene.json)")
    n.add_argument("--version", default="v1.0-mini", help="table folder (default v1.0-mini)")
    n.add_argument("--no-filter-states", action="store_true", help="keep radar points the devkit filters drop")
    r = sub.add_parser("rosbag", help="a ROS 1 .bag or a ROS 2 bag folder (sqlite3 / mcap)")
    r.add_argument("path", help="the bag")
    r.add_argument("--mapping", help="mapping TOML (topics, frames); default: detect one and save it in the session")
    for q in (n, r):
        q.add_argument("--out", help="session folder to create (default: sessions/<name>)")
        q.add_argument("--name", help="session name (default: the scene / bag name)")
        q.add_argument("--force", action="store_true", help="overwrite an existing session.toml")


def _check_out(out: Path, force: bool) -> None:
    check_output_place(out / "session.toml")
    if (out / "session.toml").exists() and not force:
        raise DataError("a session already exists here (use --force to overwrite its session.toml)",
                        path=out / "session.toml")


def run(args: argparse.Namespace) -> int:
    src = Path(args.path).expanduser().resolve()
    if args.out:  # a read-only place is found before the recording is read
        _check_out(Path(args.out), args.force)
    source: dict[str, Any]
    extra_files: dict[str, str] = {}
    if args.kind == "nuscenes":
        from core.sources import nuscenes

        seq = nuscenes.load(src, version=args.version, scene=args.scene, filter_states=not args.no_filter_states)
        source = {"kind": "nuscenes", "dataroot": str(src), "version": args.version, "scene": seq.name}
        if args.no_filter_states:
            source["filter_states"] = False
        default_name = seq.name
        summary = (f"scene {seq.name}: {len(seq)} LiDAR frames ({int(seq.is_key_frame.sum())} key frames), "
                   f"{len(seq.radar_sensors)} radars, {seq.times[-1] - seq.times[0]:.1f} s")
    else:
        from core.sources import rosbag

        if args.mapping:
            mapping_path = Path(args.mapping).expanduser().resolve()
            seq = rosbag.load(src, mapping_path)
            source = {"kind": "rosbag", "path": str(src), "mapping": str(mapping_path)}
        else:
            mapping = rosbag.detect_mapping(src)
            seq = rosbag.load(src, mapping)
            extra_files["mapping.toml"] = "# proposed by radarviz import (edit to taste)\n" + rosbag.mapping_toml(mapping)
            source = {"kind": "rosbag", "path": str(src), "mapping": "mapping.toml"}
        default_name = seq.name
        span = seq.times[-1] - seq.times[0] if len(seq) else 0.0
        summary = (f"bag {src.name}: {len(seq)} frames, {len(seq.radar_sensors)} radar topics, "
                   f"{len(seq.radar)} radar detections, {span:.1f} s")
        summary += "".join(f"\nnote: {n}" for n in getattr(seq, "notices", []))
    name = args.name or default_name
    out = Path(args.out) if args.out else Path("sessions") / name
    _check_out(out, args.force)
    created = make_folders(out)
    doc = {"session": {"name": name, "description": f"imported from {src}"}, "source": source,
           "model": {"checkpoint": "bundled"}}
    try:  # atomic writes: a read-only or full disk leaves no temp file and no empty folder
        for fname, text in extra_files.items():
            atomic_write(out / fname, text)
        atomic_write(out / "session.toml", f"# created by radarviz import {args.kind}\n" + tomli_w.dumps(doc))
    except DataError:
        remove_created(created)
        raise
    print(summary)
    print(f"session written: {out / 'session.toml'}  (open with: radarviz serve --session {out})")
    return 0
