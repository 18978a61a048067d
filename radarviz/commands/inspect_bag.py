"""``radarviz inspect-bag BAG``: list a bag's topics (type, messages, rate, point fields) and propose a mapping TOML."""

from __future__ import annotations

import argparse
from pathlib import Path

from core.sources import rosbag
from core.sources.ros.mapping import proposal_notes
from core.sources.ros.report import topic_rows


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="a ROS 1 .bag file or a ROS 2 bag folder")
    p.add_argument("--write-mapping", metavar="FILE", help="also save the proposed mapping to FILE")


def run(args: argparse.Namespace) -> int:
    from core.timing import print_table

    path = Path(args.bag)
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
    if args.write_mapping:
        Path(args.write_mapping).write_text(text)
        print(f"written: {args.write_mapping}")
    return 0
