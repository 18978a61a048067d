"""Benchmark of the app's whole-sequence metrics (radarviz.sequence_metrics) on a session:

    python -m radarviz.sequence_bench [--session sessions/demo] [--every 10] [--setting "torch fp32"]
                                      [--compare CKPT] [--json FILE]

Times, on a fresh pipeline (as the app after opening the session): the first running totals (after
``--every`` labelled frames) and the full result; then the pass again after a score-threshold move and
after a p_occ move (no network, no pipeline: the per-frame statistics are reused). Prints the load
average and the fp32 matmul GFLOP/s measured before and after, CPU seconds beside wall seconds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

from core.timing import matmul_gflops, print_table

_ROOT = Path(__file__).resolve().parents[1]


def _timed(fn) -> tuple[object, float, float]:
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def run(session_dir: str, every: int, setting: str | None, compare: str | None) -> dict:
    from radarviz.inference import default_setting
    from radarviz.pipeline import Params, Pipeline
    from radarviz.sequence_metrics import SequenceMetrics, runs_of, with_thresholds
    from radarviz.session import Session

    session = Session.load(session_dir)
    seq = session.open_sequence()
    ckpt = str(session.checkpoint_path())
    setting = setting or default_setting(ckpt)[0]
    p = Params(config=session.config, checkpoint=ckpt, precision=setting,
               compare=(compare, setting) if compare else None)
    pipe = Pipeline(seq)
    sm = SequenceMetrics(pipe)
    mm0, load0 = matmul_gflops(2048), os.getloadavg()[0]
    t0 = time.perf_counter()
    first: dict = {}

    def on_partial(part) -> None:
        if not first:
            first.update(done=part.done, total=part.total, wall_s=time.perf_counter() - t0)
    out, wall, cpu = _timed(lambda: sm.run(runs_of(p), every=every, min_interval_s=0.0, on_partial=on_partial))
    rows = [{"pass": f"cold: first numbers ({first.get('done')}/{first.get('total')} frames)",
             "wall s": first.get("wall_s"), "cpu s": "", "network runs": ""},
            {"pass": f"cold: full result ({out.total} frames)", "wall s": wall, "cpu s": cpu,
             "network runs": pipe.counts["network"]}]
    nets = pipe.counts["network"]
    th = tuple(min(0.95, t + 0.1) for t in p.config.model.score_thresholds)
    q = with_thresholds(p, th)
    _, wall, cpu = _timed(lambda: sm.run(runs_of(q)))
    rows.append({"pass": "score thresholds moved", "wall s": wall, "cpu s": cpu,
                 "network runs": pipe.counts["network"] - nets})
    r = q.with_config(model=dataclasses.replace(q.config.model, p_occ=0.6))
    _, wall, cpu = _timed(lambda: sm.run(runs_of(r)))
    rows.append({"pass": "p_occ moved", "wall s": wall, "cpu s": cpu, "network runs": pipe.counts["network"] - nets})
    mm1, load1 = matmul_gflops(2048), os.getloadavg()[0]
    title = (f"whole-sequence metrics, {session_dir}, {setting}{' vs ' + compare if compare else ''} "
             f"(matmul fp32 {mm0:.0f} -> {mm1:.0f} GFLOP/s; load {load0:.1f} -> {load1:.1f})")
    print_table(title, rows, ["pass", "wall s", "cpu s", "network runs"])
    a = out.metrics["A"]
    print(f"A: vehicle AP {a['ap']['vehicle']:.3f}, mAP {a['map']:.3f} over {out.total} labelled frames")
    return {"session": session_dir, "setting": setting, "compare": compare, "rows": rows,
            "matmul_gflops": {"before": mm0, "after": mm1}, "load": {"before": load0, "after": load1},
            "map": a["map"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m radarviz.sequence_bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--session", default=str(_ROOT / "sessions" / "demo"))
    ap.add_argument("--every", type=int, default=10, help="labelled frames between running totals")
    ap.add_argument("--setting", default=None, help='inference setting, e.g. "torch fp32" (default: the app\'s)')
    ap.add_argument("--compare", default=None, metavar="CKPT", help="a checkpoint B run beside the session's")
    ap.add_argument("--json", default=None, metavar="FILE")
    args = ap.parse_args(argv)
    res = run(args.session, args.every, args.setting, args.compare)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
