"""``radarviz session new DEST [...]``, ``radarviz session save-as SRC DEST`` and
``radarviz session cluster DIR auto|HOST:PORT|local|none``.

new: a fresh session folder with a session.toml. ``--like SESSION`` copies another session's [source],
[model] and [config] (paths rebased) without its labels or state; otherwise a synthetic source
(``--scenario``, ``--seed``, ``--duration``, ``--rig``). save-as: copy session.toml, labels.journal,
state.toml and reports/ to DEST (see radarviz.session.create.save_as).

DEST must be a new folder under the sessions root: ``--sessions-root`` or, by default, the parent of
SRC / the ``--like`` session (for a plain ``new``: DEST's parent). An existing folder, session or not,
is refused, and nothing is created outside the root (radarviz.session.create.under_root).

cluster: write the session's ``[cluster] address`` (``none`` removes it): the app's jobs that take
``--ray`` (ablate, export, and the dataset-level commands that have it) run on that Ray cluster.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from radarviz.session.create import new_like, new_session, save_as, set_cluster


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", required=True)
    n = sub.add_parser("new", help="create a session folder")
    n.add_argument("dest")
    n.add_argument("--name")
    n.add_argument("--like", metavar="SESSION", help="take source, model and config from this session")
    n.add_argument("--scenario", default="urban", choices=("urban", "highway"))
    n.add_argument("--seed", type=int, default=0)
    n.add_argument("--duration", type=float, default=20.0, help="seconds of synthetic drive")
    n.add_argument("--rig", default="paper8", choices=("paper8", "nuscenes5"))
    n.add_argument("--sessions-root", metavar="DIR",
                   help="DEST must be under this folder (default: the --like session's parent, else DEST's parent)")
    s = sub.add_parser("save-as", help="copy a session (labels, state, reports) to a new folder")
    s.add_argument("src")
    s.add_argument("dest")
    s.add_argument("--name")
    s.add_argument("--sessions-root", metavar="DIR", help="DEST must be under this folder (default: SRC's parent)")
    c = sub.add_parser("cluster", help="set the Ray cluster the session's jobs run on")
    c.add_argument("dir", help="session folder")
    c.add_argument("address", help="auto, HOST:PORT, ray://HOST:PORT, local, or none (this machine, no Ray)")


def run(args: argparse.Namespace) -> int:
    if args.action == "cluster":
        address = None if args.address.strip().lower() == "none" else args.address
        set_cluster(args.dir, address)
        print(f"session {args.dir}: jobs run on {address or 'this machine'}")
        return 0
    args.dest = Path(args.dest).expanduser().absolute()  # a shell path: relative to the working folder
    if args.action == "new":
        if args.like:
            root = args.sessions_root or Path(args.like).resolve().parent
            out = new_like(args.like, args.dest, args.name, root=root)
        else:
            root = args.sessions_root or args.dest.parent
            out = new_session(args.dest, name=args.name, root=root, source={
                "kind": "synthetic", "scenario": args.scenario, "seed": args.seed,
                "duration_s": float(args.duration), "rig": args.rig, "lidar_beams": 32})
        print(f"created session {out}")
    else:
        root = args.sessions_root or Path(args.src).resolve().parent
        out = save_as(args.src, args.dest, name=args.name, root=root)
        print(f"saved session {args.src} as {out}")
    return 0
