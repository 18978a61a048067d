"""Helpers for the browser tests of the labelling, jobs and session tabs: a session server in its own process (so it can be
kill -9'ed and restarted) and page helpers for the Labels / Jobs tabs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from radarviz.session import create as session_create

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


def make_session(folder: Path, duration_s: float = 2.0) -> Path:
    """A small synthetic session (2 s urban, 256 px grid) that core.train / core.evaluate can open."""
    return session_create.new_session(
        folder, source={"kind": "synthetic", "scenario": "urban", "seed": 3, "duration_s": duration_s,
                        "rig": "paper8", "lidar_beams": 32},
        config={"grid": {"size_px": 256, "extent_m": 50.0}, "model": {"input_size": 256}})


class Server:
    """``tests/browser/serve_session.py SESSION PORTFILE`` as a child process."""

    def __init__(self, session: Path, timeout_s: float = 300.0) -> None:
        self.session = session
        self.port_file = session.parent / f".url-{session.name}"
        self.port_file.unlink(missing_ok=True)
        self.log = open(session.parent / f"server-{session.name}.log", "ab")
        self.proc = subprocess.Popen([sys.executable, str(HERE / "serve_session.py"), str(session),
                                      str(self.port_file)], stdout=self.log, stderr=subprocess.STDOUT,
                                     cwd=str(ROOT), start_new_session=True)
        t_end = time.time() + timeout_s
        while not self.port_file.exists():
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}; see {self.log.name}")
            if time.time() > t_end:
                self.kill()
                raise TimeoutError("server did not come up")
            time.sleep(0.1)
        self.url = self.port_file.read_text().strip()  # with the token of this start
        self.port = int(self.url.split(":")[2].split("/")[0])

    def kill(self) -> None:
        """kill -9 the whole server (its job children too)."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)
        self.log.close()


# panels that share a tab with another (radarviz/app.py, radarviz/app_session_tabs.py): the tab they are in
PANEL_TAB = {"Sweep": "Thresholds", "Review": "Labels", "Jobs": "Session"}


def open_tab(pg, name: str) -> None:
    """Open the tab of panel ``name`` (a tab name, or a panel of PANEL_TAB)."""
    pg.get_by_role("tab", name=PANEL_TAB.get(name, name), exact=True).click()


def row_input(pg, label: str):
    row = pg.get_by_text(label, exact=True).first.locator("xpath=ancestor::div[.//input][1]")
    return row.locator("input").first


def choose(pg, label: str, option_prefix: str) -> str:
    """Pick the first dropdown option starting with option_prefix; returns its text."""
    row_input(pg, label).click()
    opts = pg.get_by_role("option")
    opts.first.wait_for(timeout=10000)
    for k in range(opts.count()):
        t = opts.nth(k).inner_text().strip()
        if t.startswith(option_prefix):
            opts.nth(k).click()
            return t
    raise AssertionError(f"no option starting with {option_prefix!r}")


def wait_selected(pg, key: str, timeout_ms: float = 30000) -> None:
    """Wait until the Labels panel says ``key`` is selected (its fields are then in sync)."""
    pg.wait_for_function(
        "k => [...document.querySelectorAll('strong')].some(s => s.textContent.trim() === k)", arg=key,
        timeout=timeout_ms)
    time.sleep(0.3)  # the field values arrive in the same batch as the heading


def set_number(pg, label: str, value: float) -> None:
    box = row_input(pg, label)
    box.fill(f"{value:.3f}")
    box.press("Enter")


def number(pg, label: str) -> float:
    return float(row_input(pg, label).input_value())


def wait_number(pg, label: str, value: float, tol: float = 0.011, timeout_s: float = 20.0) -> None:
    t_end = time.time() + timeout_s
    v = None
    while time.time() < t_end:
        try:
            v = number(pg, label)
            if abs(v - value) <= tol:
                return
        except ValueError:
            pass
        time.sleep(0.1)
    raise AssertionError(f"{label} shows {v}, expected {value}")
