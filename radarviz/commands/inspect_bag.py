"""``radarviz inspect-bag BAG``: list a bag's topics (type, messages, rate, point fields) and propose a mapping TOML."""

from __future__ import annotations

import argparse
from pathlib import Path

from core.errors import DataError
from core.fsio import atomic_write, check_file_replaceable
from core.sources import rosbag
from core.sources.ros.mapping import proposal_notes
from core.sources.ros.report import topic_rows

#: First line of a mapping file inspect-bag writes: how --overwrite knows the file is one of ours.
MAPPING_HEADER = "# radarviz-mapping/1: proposed by radarviz inspect-bag (edit to taste)\n"


def _ours(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(len(MAPPING_HEADER)) == MAPPING_HEADER.encode()
    except OSError:
        return False


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="a ROS 1 .bag file or a ROS 2 bag folder")
    p.add_argument("--write-mapping", metavar="FILE", help="also save the proposed mapping to FILE (a new file, "
                   "or one inspect-bag wrote with --overwrite)")
    p.add_argument("--overwrite", action="store_true", help="replace a mapping FILE that inspect-bag wrote")


def run(args: argparse.Namespace) -> int:
    from core.timing import print_table

    path = Path(args.bag)
    out = Path(args.write_mapping) if args.write_mapping else None
    if out is not None:  # before the bag is read: a missing folder, a foreign or existing file
        if not out.parent.is_dir():
            raise DataError(f"cannot write the mapping: the folder {out.parent} does not exist", path=out)
        check_file_replaceable(out, args.overwrite, _ours, "mapping file")
    topics = rosbag.probe(path)
    print_table(f"{path}", topic_rows(topics), ["topic", "type", "messages", "rate_hz", "points", "frame_id", "fields"])
    try:
        mapping = rosbag.detect_mapping(path, topics)
    except Exception as e:  # no radar topic: still useful to see the topics above
        print(f"\nno mapping proposed: {e}")
        return 2
    text = rosbag.mapping_toml(mapping)
    notes = proposal_notes(topics)
    if notes:  # which field fed each radarviz column, as comments in the proposal
        text = "".join(f"# {line}\n" for line in notes) + "\n" + text
    print("\n# proposed mapping (radarviz import rosbag BAG --mapping FILE)\n" + text)
    if out is not None:
        atomic_write(out, MAPPING_HEADER + text)
        print(f"written: {out}")
    return 0
