"""The SIGSEGV that killed a long pytest process: OpenVINO's CPU plugin left its own alternate signal stack
on the thread that ran a model, unmapped when the model was dropped in another thread; the next signal with
a Python handler (SIGCHLD, a child exiting while the thread waited) killed the process. Run in a child
process, so the old failure is an exit code (-11) and not a dead test run."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from core.inference.signal_stack import own_signal_stack, signal_stack

ROOT = Path(__file__).resolve().parents[3]

SCENARIO = '''
import gc, signal, subprocess, sys, threading
import numpy as np
from core.config import ModelConfig
from core.inference import load_session
from core.inference.signal_stack import signal_stack
from core.model.net import NVRadarNet

model = NVRadarNet(ModelConfig(width=0.25, input_size=64)).eval()
x = np.zeros((1, 5, 64, 64), np.float32)
before = signal_stack()
s = load_session(model, backend="openvino", precision="fp32", threads=1)
s.run(x)
box = [s]
del s
t = threading.Thread(target=lambda: (box.clear(), gc.collect()))  # the last reference dies elsewhere
t.start()
t.join()
assert signal_stack() == before, (signal_stack(), before)
signal.signal(signal.SIGCHLD, lambda *a: None)  # a Python handler, as torch's DataLoader installs one
subprocess.run([sys.executable, "-c", "pass"])  # the child exits while this thread waits
print("survived")
'''


def test_own_signal_stack_puts_the_threads_stack_back():
    if signal_stack() is None:
        pytest.skip("sigaltstack is read on Linux only")
    import ctypes

    before = signal_stack()
    buf = ctypes.create_string_buffer(65536)

    class StackT(ctypes.Structure):
        _fields_ = [("ss_sp", ctypes.c_void_p), ("ss_flags", ctypes.c_int), ("ss_size", ctypes.c_size_t)]

    libc = ctypes.CDLL(None)
    with own_signal_stack():  # a library that installs its own stack inside the call
        libc.sigaltstack(ctypes.byref(StackT(ctypes.addressof(buf), 0, 65536)), None)
        assert signal_stack() == (ctypes.addressof(buf), 65536)
    assert signal_stack() == before


def test_a_model_dropped_in_another_thread_leaves_no_dangling_signal_stack(tmp_path):
    pytest.importorskip("openvino")
    if signal_stack() is None:
        pytest.skip("Linux only")
    (tmp_path / "scenario.py").write_text(textwrap.dedent(SCENARIO))
    r = subprocess.run([sys.executable, str(tmp_path / "scenario.py")], capture_output=True, text=True,
                       timeout=300, env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT),
                                         "OMP_NUM_THREADS": "1", "HOME": str(tmp_path)})
    assert r.returncode == 0 and "survived" in r.stdout, (r.returncode, r.stderr[-2000:])
