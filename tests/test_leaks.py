"""tests/leaks.py (the suite's leak check) fails a test that leaves a thread or a child process behind
and names it, and passes a test that ends what it started."""

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

INNER = '''
import subprocess, sys, threading, time

def test_leaks_a_thread():
    threading.Thread(target=time.sleep, args=(3,), name="forgotten-worker", daemon=True).start()

def test_leaks_a_child():
    subprocess.Popen([sys.executable, "-c", "import time; time.sleep(3)"])

def test_ends_what_it_started():
    t = threading.Thread(target=time.sleep, args=(0.1,), name="joined-worker")
    t.start()
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    t.join()
'''

SHARED = '''
import threading, time
import pytest

@pytest.fixture(scope="module")
def server():
    stop = threading.Event()
    yield lambda: threading.Thread(target=stop.wait, name="served-by-the-fixture", daemon=True).start()
    stop.set()
    time.sleep(0.1)

def test_uses_the_fixtures_pool(server):
    server()  # lives until the fixture ends: not a leak of this test

def test_leaks_beside_the_fixture(server):
    threading.Thread(target=time.sleep, args=(3,), name="forgotten-beside", daemon=True).start()
'''


def test_leak_check_names_a_leaked_thread_and_child(tmp_path):
    (tmp_path / "test_inner.py").write_text(textwrap.dedent(INNER))
    (tmp_path / "test_shared.py").write_text(textwrap.dedent(SHARED))
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT), "RADARVIZ_LEAK_GRACE_S": "0.3"}
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "tests.leaks", "-p", "no:cacheprovider",
                        "--rootdir", str(tmp_path), str(tmp_path / "test_inner.py"),
                        str(tmp_path / "test_shared.py")],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env)
    out = r.stdout + r.stderr
    assert r.returncode == 1, out
    assert "5 passed, 3 errors" in out, out
    assert "test_inner.py::test_leaks_a_thread left 1 worker(s) running" in out
    assert "thread 'forgotten-worker'" in out
    assert "test_inner.py::test_leaks_a_child left 1 worker(s) running" in out and "child process pid" in out
    assert "test_ends_what_it_started left" not in out
    # beside a module fixture: checked when the module ends, naming the test; the fixture's own thread is not
    assert "module test_shared left 1 worker(s) running" in out
    assert "thread 'forgotten-beside'" in out and "appeared during test_shared.py::test_leaks_beside_the" in out
    assert "served-by-the-fixture" not in out
    assert "python threads started during the run and still alive:" in out  # the run's summary line
