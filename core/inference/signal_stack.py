"""Keep a thread's alternate signal stack across calls into OpenVINO's CPU plugin.

OpenVINO's CPU plugin (``libopenvino_intel_cpu_plugin.so``) installs an alternate signal stack of its
own (``sigaltstack``, an 11568-byte mmap) on the thread that compiles a model or runs inference, and
unmaps it when the compiled model is destroyed, restoring the previous stack only when the destroying
thread is the one it was installed on. When the last reference dies in another thread (a garbage
collection, a worker dropping a session), the first thread is left with an alternate stack that points to
unmapped memory. Python installs every signal handler with ``SA_ONSTACK``, so the next signal with a
Python handler that reaches that thread (SIGCHLD once torch's DataLoader has installed its handler: a
child exiting while the main thread waits in ``poll()`` / ``waitpid()``) cannot be delivered and the
kernel kills the process with SIGSEGV at the interrupted system call. That was the pytest process that
"died with SIGSEGV in poll() while waiting on a subprocess" (README, Tests).

:func:`own_signal_stack` saves the calling thread's alternate stack before the call and puts it back
after, so the plugin's stack is never left installed on any thread. Linux only; elsewhere it does
nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import sys
from collections.abc import Iterator

__all__ = ["own_signal_stack", "signal_stack"]


class _StackT(ctypes.Structure):  # struct stack_t (sigaltstack(2)), x86-64 and aarch64 Linux
    _fields_ = [("ss_sp", ctypes.c_void_p), ("ss_flags", ctypes.c_int), ("ss_size", ctypes.c_size_t)]


def _libc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None


_LIBC = _libc()


def signal_stack() -> tuple[int, int] | None:
    """(address, size in bytes) of the calling thread's alternate signal stack ((0, 0): none), or None
    where it cannot be read (not Linux)."""
    if _LIBC is None:
        return None
    s = _StackT()
    if _LIBC.sigaltstack(None, ctypes.byref(s)) != 0:
        return None
    return int(s.ss_sp or 0), int(s.ss_size)


@contextlib.contextmanager
def own_signal_stack() -> Iterator[None]:
    """Run the block, then give the calling thread back the alternate signal stack it had before."""
    if _LIBC is None:
        yield
        return
    saved = _StackT()
    ok = _LIBC.sigaltstack(None, ctypes.byref(saved)) == 0
    try:
        yield
    finally:
        if ok:
            now = _StackT()
            _LIBC.sigaltstack(None, ctypes.byref(now))
            if (now.ss_sp, now.ss_size) != (saved.ss_sp, saved.ss_size):
                _LIBC.sigaltstack(ctypes.byref(saved), None)
