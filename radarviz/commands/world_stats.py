"""``radarviz world-stats SPEC [SPEC ...] [--stride N] [--json FILE]``: radar statistics of synthetic drives.

SPEC: ``synthetic:urban:seed=7[,duration_s=20]`` (the ``--data`` form) or a session folder whose
source is synthetic (``sessions/demo``). Prints, per category (vehicle / pedestrian / cyclist
detections, clutter from structures and from the ground, ghosts, false alarms), the RCS mean,
spread, percentiles and histogram and the share below -40 dBsm; detections per sweep per sensor
and ghosts per sweep; detections per labelled object against range; the detections inside labels
at RCS cutoffs -60 / -40 / -10 dBsm; and why label clean-up drops labels
(core.bench.world_stats). ``--json`` writes the same figures.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from core.errors import DataError

_MAKE_SEQUENCE_KEYS = ("scenario", "seed", "duration_s", "rig", "lidar_beams")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("specs", nargs="+", metavar="SPEC", help="synthetic:SCENARIO:seed=N[,duration_s=S] or a session folder")
    p.add_argument("--stride", type=int, default=5, help="label statistics on every n-th frame (default 5)")
    p.add_argument("--json", default=None, help="also write the figures to this JSON file")


def synthetic_spec(text: str) -> dict[str, Any]:
    """make_sequence arguments of one SPEC; DataError for anything but a synthetic source."""
    from core.sources import parse_spec

    if Path(text).is_dir():
        from radarviz.session import Session

        spec = dict(Session.load(text).source)
        where = f"session {text}"
    else:
        spec = parse_spec(text)
        where = f"spec {text!r}"
    if spec.get("kind") != "synthetic":
        raise DataError(f"world-stats: {where} is not a synthetic source (kind {spec.get('kind')!r})")
    unknown = sorted(set(spec) - {"kind", *_MAKE_SEQUENCE_KEYS})
    if unknown:
        raise DataError(f"world-stats: {where}: unknown key(s) {unknown}")
    return {k: v for k, v in spec.items() if k != "kind"}


def run(args: argparse.Namespace) -> int:
    from core.bench.world_stats import format_stats, world_stats

    if args.stride < 1:
        raise DataError(f"world-stats: --stride must be at least 1, got {args.stride}")
    specs = [synthetic_spec(s) for s in args.specs]
    st = world_stats(specs, stride=args.stride)
    print(format_stats(st))
    if args.json:
        try:
            Path(args.json).write_text(json.dumps(st, indent=1))
        except OSError as e:
            raise DataError(f"world-stats: cannot write {args.json}: {e}") from e
    return 0
