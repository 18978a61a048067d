"""Print the part-2 numbers: `python tests/app2/bench_part2.py [--quick]` (see docs/labelling.md)."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from radarviz.panels.sessions import main_bench  # noqa: E402

if __name__ == "__main__":
    sys.exit(main_bench("--quick" in sys.argv))
