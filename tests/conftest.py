import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

os.environ.setdefault("OMP_NUM_THREADS", "2")

# every test and test module must end the threads and child processes it started (tests/leaks.py)
pytest_plugins = ("tests.leaks",)
