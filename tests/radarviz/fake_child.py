"""A stand-in for `radarviz train`: writes metrics.jsonl and a checkpoint, or crashes, or hangs.

usage: fake_child.py MODE STEPS DELAY   (MODE: ok | crash | hang | logonly | ignore-term)
"""
import json
import signal
import sys
import time
from pathlib import Path

mode, steps, delay = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
if mode == "ignore-term":
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
out = Path("out")
out.mkdir(exist_ok=True)
with open(out / "metrics.jsonl", "a") as f:
    for s in range(1, steps + 1):
        if mode == "logonly":
            print(f"step {s}/{steps}", flush=True)
        else:
            f.write(json.dumps({"step": s, "total": steps, "loss": 1.0 / s, "loss_cls": 0.5 / s,
                                "weight_cls": 1.0 + 0.01 * s}) + "\n")
            f.flush()
        print(f"working {s}", flush=True)
        if mode == "crash" and s == 2:
            raise RuntimeError("boom: the fake trainer failed")
        time.sleep(delay)
    if mode in ("hang", "ignore-term"):
        time.sleep(600)
(out / "final.pt").write_bytes(b"weights")
if mode != "logonly":
    with open(out / "metrics.jsonl", "a") as f:
        f.write(json.dumps({"event": "done", "checkpoint": "final.pt"}) + "\n")
print("done", flush=True)
