"""``radarviz export-labels SESSION --format json|nuscenes|kitti --output PATH``: a session's corrected
labels; the formats, the refusals and the overwrite rules are radarviz.labelling.export's."""

from __future__ import annotations

import argparse

from radarviz.labelling.export import write_labels


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("session", help="session folder (with session.toml)")
    p.add_argument("--format", choices=("json", "nuscenes", "kitti"), default="json")
    p.add_argument("--output", required=True, help="output file (.json) or, for nuscenes, a folder; for kitti a folder")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing output, only if export-labels wrote it")


def run(args: argparse.Namespace) -> int:
    out = write_labels(args.session, args.format, args.output, overwrite=args.overwrite)
    print(f"wrote {args.format} labels to {out}")
    return 0
