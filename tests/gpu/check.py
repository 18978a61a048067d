"""``make gpu-check``: the GPU tests, then ``radarviz bench gpu``, as one table (under 8 minutes on one GPU).

    PYTHONPATH=. python tests/gpu/check.py [--out DIR]

1. pytest on tests/gpu (marker ``gpu``): CUDA inference sessions at fp32 / fp16 / bf16 with and
   without CUDA graphs against PyTorch fp32 on the CPU (parity tolerance), one training step and 50
   steps of the demo preset on CUDA (loss going down), torchrun with one process on nccl, the app
   drawing 20 frames with CUDA inference; one row per test with its outcome and time.
2. ``python -m core.bench.gpu``: the 800x800 network at each precision against the GPU's GEMM floor
   measured in the same run, and the int8 QDQ file on ONNX Runtime's GPU providers (or why not).

Exit 0 when every test passed (or, with no CUDA device, after saying so), 1 otherwise. ``--out``
keeps the JUnit XML, the benchmark's JSON and the whole log.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from core.bench.common import print_table  # noqa: E402
from core.bench.gpu import no_cuda_reason  # noqa: E402

TEST_BUDGET_S = 420  # the tests' share of the 8 minutes; the benchmark takes the rest


def _env() -> dict[str, str]:
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path, "PYTHONUNBUFFERED": "1"}


def test_rows(junit: Path) -> list[dict]:
    """One row per test case of a JUnit XML file: name, outcome, seconds, the first line of a failure."""
    rows = []
    for case in ET.parse(junit).getroot().iter("testcase"):
        outcome, why = "passed", ""
        for tag in ("failure", "error", "skipped"):
            el = case.find(tag)
            if el is not None:
                outcome = {"failure": "FAILED", "error": "ERROR", "skipped": "skipped"}[tag]
                why = (el.get("message") or el.text or "").strip().splitlines()[0][:110] if (el.get("message") or el.text) else ""
                break
        rows.append({"test": f"{case.get('classname', '').split('.')[-1]}::{case.get('name')}", "outcome": outcome,
                     "s": float(case.get("time", 0.0)), "note": why})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="folder for junit.xml, bench.json and log.txt (default: a temp folder)")
    args = ap.parse_args(argv)
    why = no_cuda_reason()
    if why is not None:
        print(f"gpu-check: no GPU here ({why}); nothing to check. The CPU suite (make test) is unchanged.")
        return 0
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="gpu-check-"))
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tests = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/gpu",
                            f"--junitxml={out / 'junit.xml'}", "--timeout", str(TEST_BUDGET_S)],
                           cwd=ROOT, env=_env(), capture_output=True, text=True)
    t_tests = time.perf_counter() - t0
    bench = subprocess.run([sys.executable, "-m", "core.bench.gpu", "--json", str(out / "bench.json")],
                           cwd=ROOT, env=_env(), capture_output=True, text=True)
    t_all = time.perf_counter() - t0
    (out / "log.txt").write_text(tests.stdout + tests.stderr + "\n\n" + bench.stdout + bench.stderr)
    import torch

    print(f"gpu-check on {torch.cuda.get_device_name(0)} (torch {torch.__version__}, CUDA {torch.version.cuda}); "
          f"tests {t_tests:.0f} s, all {t_all:.0f} s; files in {out}")
    rows = test_rows(out / "junit.xml") if (out / "junit.xml").is_file() else []
    print_table("GPU tests (pytest tests/gpu)", rows, ["test", "outcome", "s", "note"])
    if not rows:
        print(tests.stdout[-3000:] + tests.stderr[-3000:])
    print(bench.stdout)
    if bench.returncode != 0:
        print(f"bench gpu failed (exit {bench.returncode}):\n{bench.stderr[-3000:]}")
    if tests.returncode != 0:
        print(tests.stdout[-4000:])
    summary = {"tests_exit": tests.returncode, "bench_exit": bench.returncode, "tests": rows, "seconds": t_all}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return 0 if tests.returncode == 0 and bench.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
