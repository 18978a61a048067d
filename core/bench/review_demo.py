"""``radarviz bench review-demo``: how many of the demo queue's top 60 rows are model pieces of its
correctly labelled long vehicles (target at most 3; 16 of 60 before the queue matched by footprint and
grouped by object).

The queue is built as ``radarviz review --checkpoint models/demo.pt --data sessions/demo`` builds it (the
checkpoint's parity setting); a row is such a piece when it names no label and every finding of it lies
within 2 m of the footprint of a vehicle label at least 8 m long in its frame
(:func:`core.bench.review.long_vehicle_pieces`). The demo's labels are the synthetic world's own boxes.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from core.bench.common import print_table, run_standalone, write_json
from core.bench.review import LONG_M, long_vehicle_pieces


def main(args: argparse.Namespace) -> int:
    """The demo queue's top 60 rows that are pieces of its labelled long vehicles (the table and --json)."""
    from core.review.run import open_review_data

    ckpt = getattr(args, "checkpoint", None) or "models/demo.pt"
    prep = open_review_data(ckpt, "sessions/demo")
    t0 = time.perf_counter()
    items = prep.build()
    seconds = time.perf_counter() - t0
    labels_of = {i: st.labels for i in range(len(prep.seq)) if (st := prep.cache.peek(prep.key, i)) is not None}
    pieces = long_vehicle_pieces(items, labels_of, 60)
    long_tracks = sorted({int(t) for b in labels_of.values() if b is not None and len(b)
                          for t in b.track_id[(b.label == 0) & (b.size[:, 0] >= LONG_M)]})
    rows: list[dict[str, Any]] = [
        {"figure": "rows (groups) in the queue", "value": len(items)},
        {"figure": "top 60 rows that are pieces of labelled long vehicles", "value": f"{len(pieces)} of 60 (target <= 3)"},
        {"figure": f"long vehicle tracks (>= {LONG_M:g} m)", "value": ", ".join(map(str, long_tracks)) or "none"},
        {"figure": "build", "value": f"{seconds:.1f} s ({prep.setting})"}]
    print_table(f"review queue on the demo: {ckpt}", rows, ["figure", "value"])
    write_json(getattr(args, "json", None), {
        "benchmark": "review-demo", "checkpoint": ckpt, "setting": prep.setting, "rows": len(items),
        "long_vehicle_pieces_top60": len(pieces), "long_vehicle_tracks": long_tracks,
        "pieces": [it.to_dict() for it in pieces], "top_rows": [it.to_dict() for it in items[:60]]})
    return 0



if __name__ == "__main__":
    run_standalone(main, __doc__)
